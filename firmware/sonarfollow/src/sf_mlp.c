/* Integer-only dense layers; see sf_mlp.h. Bit-exact with export/quantize.py:forward_int.
 *
 * The rows are computed in groups of four (then two, then one): each input is loaded once per
 * group and multiplied into four accumulators, whose weights lie next to each other in flash
 * (the exporter interleaves them), so one LPM Z+ stream walks the whole layer. On the AVR each
 * layer is one assembly body: the input sum, the dot products in registers (LPM Z+, MUL, 24-bit
 * add for uint8 inputs; two MULs for int16 inputs, into 24 or 32 bits), and the requantisation
 * straight from the accumulators, four rows at a time inline; sf_mlp_forward3 chains three
 * bodies in one call, each uint8 layer's input sum taken from the previous layer's stores. The
 * portable C below computes the same integers and is what the host builds run. */
#include "sf_mlp.h"

#include "sf_pgm.h"

int16_t sf_requant(int32_t acc, uint8_t shift, int16_t lo, int16_t hi)
{
    /* floor(acc / 2^s) as whole-byte moves, then at most 7 single-bit shifts on 16 bits (the
     * rounding half-step is already in the bias). Saturating to int16 between the two is exact
     * because the final bounds lie in [-256, 255] = [INT16_MIN >> 7, INT16_MAX >> 7]. */
    switch (shift >> 3) {
    case 0: break;
    case 1: acc >>= 8; break; /* arithmetic shifts of signed values (gcc, avr-gcc) */
    case 2: acc >>= 16; break;
    default: acc >>= 24; break;
    }
    int16_t t;
    if (acc > INT16_MAX) {
        t = INT16_MAX;
    } else if (acc < INT16_MIN) {
        t = INT16_MIN;
    } else {
        t = (int16_t)acc;
    }
    t = (int16_t)(t >> (shift & 7u));
    if (t < lo) {
        return lo;
    }
    if (t > hi) {
        return hi;
    }
    return t;
}

#ifdef __AVR__
/* A whole layer in assembly (file-scope, so arduino-mk needs no .S rule; avr-gcc's calling
 * convention: l r25:24, x r23:22, y r21:20; r2-r17 and Y saved; the layer table lives in SRAM):
 * each pair of C entries sets T for an int16 (PWM) output and calls the layer's body, which loads
 * the layer (weights, records, sizes): the sum of the inputs (the offset-binary correction
 * -128 * sum x), then per group of rows the dot products in registers, started from that
 * correction (SRAM, lds), then the requantisation from the accumulators (the 4-row routine .Lg4,
 * or per row sf_rq24 on the accumulator moved into V): bias from the row record, shift (24-bit
 * ReLU layers: one shift code), saturation, store through Y. Z walks the weights; during a group's requantisation X keeps the
 * weight pointer and Z walks the records. The rows of a group are assigned to accumulators so
 * that the group's first row is already in V (a 2-row group's: the 4-row routine's last two).
 * r25 is zero. */
#define SF_S(...) #__VA_ARGS__ "\n\t"
#define SF_PUSH_ALL                                                                                              \
    SF_S(push r2) SF_S(push r3) SF_S(push r4) SF_S(push r5) SF_S(push r6) SF_S(push r7) SF_S(push r8)            \
    SF_S(push r9) SF_S(push r10) SF_S(push r11) SF_S(push r12) SF_S(push r13) SF_S(push r14) SF_S(push r15)      \
    SF_S(push r16) SF_S(push r17) SF_S(push r28) SF_S(push r29)
#define SF_POP_ALL                                                                                               \
    SF_S(pop r29) SF_S(pop r28) SF_S(pop r17) SF_S(pop r16) SF_S(pop r15) SF_S(pop r14) SF_S(pop r13)            \
    SF_S(pop r12) SF_S(pop r11) SF_S(pop r10) SF_S(pop r9) SF_S(pop r8) SF_S(pop r7) SF_S(pop r6) SF_S(pop r5)   \
    SF_S(pop r4) SF_S(pop r3) SF_S(pop r2)
/* Two C entries, T clear (uint8 output) and T set (int16 output), into the shared saving of
 * the registers (.Lsf_enter), which calls the layer's body. A body takes l r25:24, x r23:22, y in
 * Y, T, and returns the sum of its uint8 outputs in r21:r20 (the next layer's input sum: the
 * chain sf_mlp_forward3 hands it on); it loads the layer: Z = wu, the records into (rl, rh),
 * n_in r18, n_out into nout, x into SRAM (sf_mlp_x: each group starts X there). */
#define SF_ENTRIES(u8out, i16out, body)                                                                       \
    ".section .text." #u8out ",\"ax\",@progbits\n\t.global " #u8out "\n\t.type " #u8out ", @function\n" #u8out ":\n\t" SF_S(clt) SF_S(rjmp 1f)             \
    ".global " #i16out "\n\t.type " #i16out ", @function\n" #i16out ":\n\t" SF_S(set)                       \
    "1:\n\t" SF_S(ldi r30, pm_lo8(body)) SF_S(ldi r31, pm_hi8(body)) SF_S(rjmp .Lsf_enter) ".size " #i16out   \
    ", .-" #i16out "\n\t"
#define SF_LOAD(rl, rh, nout)                                                                                  \
    SF_S(movw r26, r24) SF_S(ld r30, X+) SF_S(ld r31, X+) SF_S(ld rl, X+) SF_S(ld rh, X+) SF_S(ld r18, X+)       \
    SF_S(ld nout, X) SF_S(sts sf_mlp_x, r22) SF_S(sts sf_mlp_x + 1, r23)
#define SF_XBASE SF_S(lds r26, sf_mlp_x) SF_S(lds r27, sf_mlp_x + 1)
/* uint8 input v = r22, weight r24: 24-bit acc (a, b, c) += w * v */
#define SF_MAC8(a, b, c) SF_S(lpm r24, Z+) SF_S(mul r24, r22) SF_S(add a, r0) SF_S(adc b, r1) SF_S(adc c, r25)
/* int16 input offset to unsigned (lo r22, hi r23): 32-bit acc (a, b, c, d) += w * (hi:lo) */
#define SF_MAC16(a, b, c, d)                                                                                     \
    SF_S(lpm r24, Z+) SF_S(mul r24, r22) SF_S(add a, r0) SF_S(adc b, r1) SF_S(adc c, r25) SF_S(adc d, r25)       \
    SF_S(mul r24, r23) SF_S(add b, r0) SF_S(adc c, r1) SF_S(adc d, r25)
#define SF_LD8 SF_S(ld r22, X+)
#define SF_LD16 SF_S(ld r22, X+) SF_S(ld r23, X+) SF_S(subi r23, 0x80)
/* an accumulator started from the layer's input-sum correction */
#define SF_INIT3(a, b, c) SF_S(lds a, sf_mlp_off) SF_S(lds b, sf_mlp_off + 1) SF_S(lds c, sf_mlp_off + 2)
#define SF_INIT4(a, b, c, d) SF_INIT3(a, b, c) SF_S(lds d, sf_mlp_off + 3)
/* the group's other accumulators: copies of V's start (lo pairs even-aligned) */
#define SF_COPY3(a, c) SF_S(movw a, r14) SF_S(mov c, r16)
#define SF_COPY4(a, c) SF_S(movw a, r14) SF_S(movw c, r16)

/* The requantisation of one row (sf_rq24: PWM outputs; the core .Lrq_core: the 4-row routine's
 * rare paths and sf_rq32), shared by both layers: V = r14, r15, r16 (24-bit) or r14..r17
 * (32-bit: sf_rq32 first adds the bias and reduces V to 24 bits exactly), Z at the row's
 * record (the bias's 3 or 4 bytes, s, m), T = int16 (PWM) output. floor(v / 2^s) as a byte selection by s
 * (0 | 1..8 | 9..16 | >= 17) and a multiply by m = 2^(8 - r), r = s - 8q in 1..8, keeping the
 * high byte (PWM: s = 8 is the byte selection alone, as its results need 17 bits); ReLU output:
 * 0 if v < 0, 255 if it does not fit a byte, added to the output sum r21:r20; PWM: clamped to
 * [-255, 255]. Clobbers r0, r1, r22, r23, r24; r25 stays zero. */
/* one row's ReLU requantisation inline (the 4-row routine below): the bias, then (v < 0: 0, to z,
 * which skips the rest) the row's shift code k (export/cgen.py:shift_code): k <= 0x80, 1 <= s <= 8,
 * m = k: hi((b:a) * m) once c = 0; 0x81 <= k <= 0xC0, 9 <= s <= 15, m = 2k mod 256: the same on
 * (c:b); 255 if it does not fit a byte (to sat); other shifts (k >= 0xE0: s = k - 0xE0) to w
 * (.Lrq_slow, then the core); stores r23 at t, adding it to the output sum r21:r20. */
#define SF_RQ_FAST(a, b, c, z, sat, w, t)                                                                       \
    SF_S(lpm r22, Z+) SF_S(add a, r22) SF_S(lpm r22, Z+) SF_S(adc b, r22) SF_S(lpm r22, Z+) SF_S(adc c, r22)     \
    SF_S(sbrc c, 7) SF_S(rjmp z) SF_S(lpm r22, Z+) SF_S(cpi r22, 0x81) SF_S(brsh 1f)                            \
    SF_S(tst c) SF_S(brne sat)                                                                                   \
    SF_S(mul b, r22) SF_S(tst r1) SF_S(brne sat) SF_S(mov r23, r0) SF_S(mul a, r22) SF_S(rjmp 2f)               \
    "1:\n\t" SF_S(cpi r22, 0xC1) SF_S(brsh w) SF_S(lsl r22)                                                    \
    SF_S(mul c, r22) SF_S(tst r1) SF_S(brne sat) SF_S(mov r23, r0) SF_S(mul b, r22)                              \
    "2:\n\t" SF_S(add r23, r1) SF_S(brcs sat) #t ":\n\t" SF_S(st Y+, r23) SF_S(add r20, r23) SF_S(adc r21, r25)
__asm__(".section .bss.sf_mlp_off,\"aw\",@nobits\n\t"
        ".local sf_mlp_off\n"
        "sf_mlp_off: .skip 4\n\t"
        ".section .bss.sf_mlp_rec,\"aw\",@nobits\n\t"
        ".local sf_mlp_rec\n"
        "sf_mlp_rec: .skip 2\n\t"
        ".section .bss.sf_mlp_x,\"aw\",@nobits\n\t"
        ".local sf_mlp_x\n"
        "sf_mlp_x: .skip 2\n\t"
        /* (the C entries' register save: linked only with them, not by sf_mlp_forward3) */
        ".section .text.sf_mlp_enter,\"ax\",@progbits\n"
        ".Lsf_enter:\n\t" SF_PUSH_ALL SF_S(movw r28, r20) SF_S(icall) SF_S(clr r1) SF_POP_ALL SF_S(ret)
        ".section .text.sf_mlp_rq,\"ax\",@progbits\n"
        /* a shift code k >= 0xE0 (s = k - 0xE0: 0, 16..31) into s, m for the core: m = 2^(7 - (s - 1) mod 8),
         * 1 from s = 24 on (floor(v / 2^24) in 24 bits; s = 0 ignores m) */
        ".Lrq_slow:\n\t" SF_S(subi r22, 0xE0) SF_S(ldi r23, 0x80) SF_S(mov r24, r22) SF_S(dec r24) SF_S(andi r24, 7)
        "1:\n\t" SF_S(breq 2f) SF_S(lsr r23) SF_S(dec r24) SF_S(rjmp 1b)
        "2:\n\t" SF_S(cpi r22, 24) SF_S(brlo .Lrq_core) SF_S(ldi r23, 1) SF_S(rjmp .Lrq_core)
        /* one ReLU row (1-row groups): as the 4-row routine's last */
        ".Lrq1:\n\t" SF_S(brts sf_rq24) SF_S(movw r2, r14) SF_S(mov r10, r16) SF_S(rjmp .Lg4n2)
        "sf_rq24:\n\t"
        SF_S(lpm r22, Z+) SF_S(add r14, r22) SF_S(lpm r22, Z+) SF_S(adc r15, r22)
        SF_S(lpm r22, Z+) SF_S(adc r16, r22) /* the bias's low 3 bytes: the sums are exact modulo 2^24 */
        SF_S(lpm r22, Z+) SF_S(lpm r23, Z+)
        ".Lrq_core:\n\t"
        SF_S(brts .Lrq_pwm)
        SF_S(sbrc r16, 7) SF_S(rjmp .Lrq_zero)
        SF_S(cpi r22, 9) SF_S(brsh .Lrq_q12)
        SF_S(tst r16) SF_S(brne .Lrq_sat)
        SF_S(tst r22) SF_S(breq .Lrq_s0)
        SF_S(mul r15, r23) SF_S(tst r1) SF_S(brne .Lrq_sat) SF_S(mov r22, r0)
        SF_S(mul r14, r23) SF_S(add r22, r1) SF_S(brcs .Lrq_sat) SF_S(rjmp .Lrq_st)
        ".Lrq_s0:\n\t" SF_S(tst r15) SF_S(brne .Lrq_sat) SF_S(mov r22, r14) SF_S(rjmp .Lrq_st)
        ".Lrq_q12:\n\t" SF_S(cpi r22, 17) SF_S(brsh .Lrq_q2)
        SF_S(mul r16, r23) SF_S(tst r1) SF_S(brne .Lrq_sat) SF_S(mov r22, r0)
        SF_S(mul r15, r23) SF_S(add r22, r1) SF_S(brcs .Lrq_sat) SF_S(rjmp .Lrq_st)
        ".Lrq_q2:\n\t" SF_S(mul r16, r23) SF_S(mov r22, r1) SF_S(rjmp .Lrq_st) /* v < 2^23: no saturation */
        ".Lrq_sat:\n\t" SF_S(ldi r22, 255)
        ".Lrq_st:\n\t" SF_S(st Y+, r22) SF_S(add r20, r22) SF_S(adc r21, r25) SF_S(ret) /* and the output sum */
        ".Lrq_zero:\n\t" SF_S(st Y+, r25) SF_S(ret)
        /* PWM: u = the selected 16 bits (signed), floor(u * m / 256) = MULSU(u_hi, m) + hi(u_lo * m)
         * into r22:r24, then clamped */
        ".Lrq_pwm:\n\t"
        SF_S(cpi r22, 9) SF_S(brsh .Lp_q12)
        SF_S(cpi r22, 8) SF_S(brne 4f) SF_S(mov r24, r15) SF_S(mov r22, r16) SF_S(rjmp .Lp_clamp) /* s = 8: v >> 8 */
        "4:\n\t" /* s <= 7: non-saturated results lie within 16 bits */
        SF_S(mov r24, r15) SF_S(lsl r24) SF_S(sbc r24, r24) SF_S(cp r16, r24) SF_S(breq 1f)
        SF_S(mov r22, r16) SF_S(rjmp .Lp_sat) /* v does not fit 16 bits: saturate by its sign */
        "1:\n\t" SF_S(tst r22) SF_S(brne 2f) SF_S(mov r24, r14) SF_S(mov r22, r15) SF_S(rjmp .Lp_clamp)
        "2:\n\t" SF_S(mov r22, r15) SF_S(mulsu r22, r23) SF_S(mov r24, r0) SF_S(mov r22, r1)
        SF_S(mul r14, r23) SF_S(add r24, r1) SF_S(adc r22, r25) SF_S(rjmp .Lp_clamp)
        ".Lp_q12:\n\t" SF_S(cpi r22, 17) SF_S(brsh .Lp_q2)
        SF_S(mov r22, r16) SF_S(mulsu r22, r23) SF_S(mov r24, r0) SF_S(mov r22, r1)
        SF_S(mul r15, r23) SF_S(add r24, r1) SF_S(adc r22, r25) SF_S(rjmp .Lp_clamp)
        ".Lp_q2:\n\t" SF_S(mulsu r16, r23) SF_S(mov r24, r1) SF_S(mov r22, r1) SF_S(lsl r22) SF_S(sbc r22, r22)
        ".Lp_clamp:\n\t" /* r22:r24 signed: keep -255..255, else saturate */
        SF_S(tst r22) SF_S(breq .Lp_store) SF_S(cpi r22, 0xFF) SF_S(brne .Lp_sat) SF_S(tst r24)
        SF_S(brne .Lp_store) SF_S(ldi r24, 1) SF_S(rjmp .Lp_store) /* -256 -> -255 */
        ".Lp_sat:\n\t" SF_S(sbrc r22, 7) SF_S(rjmp 3f) SF_S(ldi r24, 255) SF_S(clr r22) SF_S(rjmp .Lp_store)
        "3:\n\t" SF_S(ldi r24, 1) SF_S(ldi r22, 0xFF)
        ".Lp_store:\n\t" SF_S(st Y+, r24) SF_S(st Y+, r22) SF_S(ret)
        /* Four rows at once, V = (r14, r15, r16), then (r6, r7, r12), (r4, r5, r11), (r2, r3, r10),
         * Z at the first's record (.Lg4; 2-row groups enter at .Lg2 with their rows in the last two):
         * each row's ReLU requantisation inline, no call and no move per row; 1 <= s <= 15, the
         * common case, straight through from the row's shift code (s <= 8: the window one byte
         * lower, (b, a), once v < 2^16), s = 0 or s >= 16 by .Lrq_slow and the core above (the row
         * moved into V); PWM (T) by sf_rq24 per row (records of bias, s, m). Each row's rare paths
         * (z: v < 0, s: saturated, w: the slow shifts) lie within a branch's reach of it. */
        ".Lg4z0:\n\t" SF_S(adiw r30, 1) SF_S(st Y+, r25) SF_S(rjmp .Lg4n0)
        ".Lg4s0:\n\t" SF_S(ldi r23, 255) SF_S(rjmp .Lg4t0)
        ".Lg4w0:\n\t" SF_S(rcall .Lrq_slow) SF_S(rjmp .Lg4n0)
        ".Lg4pwm:\n\t" SF_S(rcall sf_rq24) SF_S(movw r14, r6) SF_S(mov r16, r12) SF_S(rcall sf_rq24) SF_S(rjmp .Lg2pwm)
        ".Lg4:\n\t" SF_S(brts .Lg4pwm)
        SF_RQ_FAST(r14, r15, r16, .Lg4z0, .Lg4s0, .Lg4w0, .Lg4t0)
        ".Lg4n0:\n\t" SF_RQ_FAST(r6, r7, r12, .Lg4z1, .Lg4s1, .Lg4w1, .Lg4t1)
        ".Lg4n1:\n\t" SF_S(rjmp .Lg4r2)
        ".Lg4z1:\n\t" SF_S(adiw r30, 1) SF_S(st Y+, r25) SF_S(rjmp .Lg4r2)
        ".Lg4s1:\n\t" SF_S(ldi r23, 255) SF_S(rjmp .Lg4t1)
        ".Lg4w1:\n\t" SF_S(movw r14, r6) SF_S(mov r16, r12) SF_S(rcall .Lrq_slow) SF_S(rjmp .Lg4r2)
        ".Lg2pwm:\n\t" SF_S(movw r14, r4) SF_S(mov r16, r11) SF_S(rcall sf_rq24) SF_S(movw r14, r2) SF_S(mov r16, r10)
        SF_S(rjmp sf_rq24)
        ".Lg4z2:\n\t" SF_S(adiw r30, 1) SF_S(st Y+, r25) SF_S(rjmp .Lg4n2)
        ".Lg4s2:\n\t" SF_S(ldi r23, 255) SF_S(rjmp .Lg4t2)
        ".Lg4w2:\n\t" SF_S(movw r14, r4) SF_S(mov r16, r11) SF_S(rcall .Lrq_slow) SF_S(rjmp .Lg4n2)
        ".Lg2:\n\t" SF_S(brts .Lg2pwm)
        ".Lg4r2:\n\t" SF_RQ_FAST(r4, r5, r11, .Lg4z2, .Lg4s2, .Lg4w2, .Lg4t2)
        ".Lg4n2:\n\t" SF_RQ_FAST(r2, r3, r10, .Lg4z3, .Lg4s3, .Lg4w3, .Lg4t3) SF_S(ret)
        ".Lg4z3:\n\t" SF_S(adiw r30, 1) SF_S(st Y+, r25) SF_S(ret)
        ".Lg4s3:\n\t" SF_S(ldi r23, 255) SF_S(rjmp .Lg4t3)
        ".Lg4w3:\n\t" SF_S(movw r14, r2) SF_S(mov r16, r10) SF_S(rjmp .Lrq_slow)
        ".text\n");

/* its 32-bit entry, in a section of its own: linked only with the 32-bit int16 layer */
__asm__(".section .text.sf_mlp_rq32,\"ax\",@progbits\n"
        "sf_rq32:\n\t"
        SF_S(lpm r22, Z+) SF_S(add r14, r22) SF_S(lpm r22, Z+) SF_S(adc r15, r22)
        SF_S(lpm r22, Z+) SF_S(adc r16, r22) SF_S(lpm r22, Z+) SF_S(adc r17, r22)
        SF_S(lpm r22, Z+) SF_S(lpm r23, Z+)
        SF_S(cpi r22, 9) SF_S(brlo 1f)
        SF_S(mov r14, r15) SF_S(mov r15, r16) SF_S(mov r16, r17) SF_S(subi r22, 8) SF_S(rjmp .Lrq_core)
        "1:\n\t" /* s <= 8: v must fit 24 bits, else saturate by the sign of r17 */
        SF_S(mov r24, r16) SF_S(lsl r24) SF_S(sbc r24, r24) SF_S(cp r17, r24) SF_S(brne 3f) SF_S(rjmp .Lrq_core)
        "3:\n\t" SF_S(brts 2f) SF_S(sbrc r17, 7) SF_S(rjmp .Lrq_zero) SF_S(rjmp .Lrq_sat)
        "2:\n\t" SF_S(mov r22, r17) SF_S(rjmp .Lp_sat)
        ".text\n");

/* uint8 inputs: accumulators V = (r14, r15, r16) row 0 of a group, (r6, r7, r12) row 1,
 * (r4, r5, r11) row 2, (r2, r3, r10) row 3 (a 2-row group: rows 2 and 3); r8:r9 the record
 * pointer, r13 n_in (its low bits pick the entry into the 4-row group's four-input loop, bit 0
 * the 2-row group's two-input one), r18 the low byte of X one past the last input
 * (needs 1 <= n_in < 128), r19 the rows left, r21:r20 the sum of the outputs so far, the
 * input base in SRAM (sf_mlp_x). */
/* one input into the four accumulators of a 4-row group */
#define SF_U8_G4_MAC SF_LD8 SF_MAC8(r14, r15, r16) SF_MAC8(r6, r7, r12) SF_MAC8(r4, r5, r11) SF_MAC8(r2, r3, r10)
#define SF_GROUP_END_U8(...) SF_S(movw r26, r30) SF_S(movw r30, r8) __VA_ARGS__ SF_S(movw r8, r30) SF_S(movw r30, r26)
__asm__(SF_ENTRIES(sf_dense_u8_u8, sf_dense_u8_i16, .Lu8_body)
        /* the body: the sum of the inputs into r21:r20 (two an iteration), then .Lu8_bodys, which
         * takes it given (in a section of its own: the 24-bit chain hands the sum on, and links
         * neither this pass nor the C entries) */
        ".section .text.sf_layer_u8sum,\"ax\",@progbits\n"
        ".Lu8_body:\n\t" SF_S(movw r26, r24) SF_S(adiw r26, 4) SF_S(ld r17, X) SF_S(clr r1) SF_S(movw r26, r22)
        SF_S(clr r20) SF_S(clr r21) SF_S(sbrs r17, 0) SF_S(rjmp 2f) SF_S(ld r20, X+) /* (r25:r24 still l) */
        "2:\n\t" SF_S(lsr r17) SF_S(breq 3f)
        "1:\n\t" SF_S(ld r0, X+) SF_S(add r20, r0) SF_S(adc r21, r1) SF_S(ld r0, X+) SF_S(add r20, r0)
        SF_S(adc r21, r1) SF_S(dec r17) SF_S(brne 1b) "3:\n\t" SF_S(rjmp .Lu8_bodys)
        ".section .text.sf_layer_u8,\"ax\",@progbits\n"
        ".Lu8_bodys:\n\t" SF_LOAD(r8, r9, r19) SF_S(clr r25) SF_S(mov r13, r18)
        /* -128 * sum x (24 bits) */
        SF_S(clr r24) SF_S(lsr r21) SF_S(ror r20) SF_S(ror r24)
        SF_S(clr r0) SF_S(clr r1) SF_S(clr r17) SF_S(sub r0, r24) SF_S(sbc r1, r20) SF_S(sbc r17, r21)
        SF_S(sts sf_mlp_off, r0) SF_S(sts sf_mlp_off + 1, r1) SF_S(sts sf_mlp_off + 2, r17)
        SF_S(clr r20) SF_S(clr r21) SF_S(add r18, r22)
        ".Lu8_g4:\n\t" SF_S(cpi r19, 4) SF_S(brsh 2f) SF_S(rjmp .Lu8_g2) "2:\n\t" SF_XBASE
        SF_INIT3(r14, r15, r16) SF_COPY3(r6, r12) SF_COPY3(r4, r11) SF_COPY3(r2, r10)
        /* four inputs an iteration, entered by n_in mod 4 (0: 5, 3: .Lu8_e3, 2: .Lu8_e2, 1: 8) */
        SF_S(sbrc r13, 1) SF_S(rjmp .Lu8_e23) SF_S(sbrc r13, 0) SF_S(rjmp 8f)
        "5:\n\t" SF_U8_G4_MAC ".Lu8_e3:\n\t" SF_U8_G4_MAC ".Lu8_e2:\n\t" SF_U8_G4_MAC "8:\n\t" SF_U8_G4_MAC
        SF_S(cpse r26, r18) SF_S(rjmp 5b) /* (the body is beyond a branch's reach) */
        SF_GROUP_END_U8(SF_S(rcall .Lg4))
        SF_S(subi r19, 4) SF_S(rjmp .Lu8_g4)
        ".Lu8_g2:\n\t" SF_S(cpi r19, 2) SF_S(brlo .Lu8_g1) SF_XBASE
        SF_INIT3(r4, r5, r11) SF_S(movw r2, r4) SF_S(mov r10, r11)
        SF_S(sbrc r13, 0) SF_S(rjmp 3f)
        "1:\n\t" SF_LD8 SF_MAC8(r4, r5, r11) SF_MAC8(r2, r3, r10)
        "3:\n\t" SF_LD8 SF_MAC8(r4, r5, r11) SF_MAC8(r2, r3, r10) SF_S(cp r26, r18) SF_S(brne 1b)
        SF_GROUP_END_U8(SF_S(rcall .Lg2))
        SF_S(subi r19, 2)
        ".Lu8_g1:\n\t" SF_S(tst r19) SF_S(breq .Lu8_done) SF_XBASE SF_INIT3(r14, r15, r16)
        "1:\n\t" SF_LD8 SF_MAC8(r14, r15, r16) SF_S(cp r26, r18) SF_S(brne 1b)
        SF_GROUP_END_U8(SF_S(rcall .Lrq1))
        ".Lu8_done:\n\t" SF_S(ret)
        ".Lu8_e23:\n\t" SF_S(sbrc r13, 0) SF_S(rjmp .Lu8_e3) SF_S(rjmp .Lu8_e2)
        ".text\n");

/* int16 inputs into 24-bit accumulators, for a layer the exporter found every row of to stay
 * within 24 bits over the inputs' whole range (export/cgen.py: then the sums are exact modulo
 * 2^24 and so is the result): the uint8 layer's registers, two multiplies per weight (12
 * cycles): the low byte of x unsigned, its high byte signed (MULSU; the product lands on the
 * top two bytes, whose sums are exact modulo 2^24 without sign extension), so x needs no offset;
 * the weight in r17 (MULSU takes r16..r23); two inputs per iteration (r13 = n_in, bit 0 the
 * entry). */
#define SF_MAC16S(a, b, c)                                                                                       \
    SF_S(lpm r17, Z+) SF_S(mul r17, r22) SF_S(add a, r0) SF_S(adc b, r1) SF_S(adc c, r25) SF_S(mulsu r23, r17)   \
    SF_S(add b, r0) SF_S(adc c, r1)
#define SF_LD16S SF_S(ld r22, X+) SF_S(ld r23, X+)
__asm__(SF_ENTRIES(sf_dense24_i16_u8, sf_dense24_i16_i16, .Li16s_body)
        ".section .text.sf_layer_i16s,\"ax\",@progbits\n"
        ".Li16s_body:\n\t" SF_LOAD(r8, r9, r16) SF_S(clr r25) SF_S(mov r13, r18)
        /* -128 * sum x (x signed), modulo 2^24 */
        SF_S(movw r26, r22) SF_S(mov r19, r18) SF_S(lsl r18) SF_S(add r18, r22) SF_S(clr r22) SF_S(clr r23)
        SF_S(clr r24)
        "1:\n\t" SF_S(ld r0, X+) SF_S(ld r1, X+) SF_S(add r22, r0) SF_S(adc r23, r1) SF_S(adc r24, r25)
        SF_S(sbrc r1, 7) SF_S(dec r24) SF_S(dec r19) SF_S(brne 1b)
        SF_S(clr r0) SF_S(lsr r24) SF_S(ror r23) SF_S(ror r22) SF_S(ror r0) /* 128 * sum = r23:r22:r0 (mod 2^24) */
        SF_S(clr r1) SF_S(clr r2) SF_S(clr r3) SF_S(sub r1, r0) SF_S(sbc r2, r22) SF_S(sbc r3, r23)
        SF_S(sts sf_mlp_off, r1) SF_S(sts sf_mlp_off + 1, r2) SF_S(sts sf_mlp_off + 2, r3)
        SF_S(mov r19, r16) SF_S(clr r20) SF_S(clr r21)
        ".Li16s_g4:\n\t" SF_S(cpi r19, 4) SF_S(brsh 2f) SF_S(rjmp .Li16s_g2) "2:\n\t" SF_XBASE
        SF_INIT3(r14, r15, r16) SF_COPY3(r6, r12) SF_COPY3(r4, r11) SF_COPY3(r2, r10)
        SF_S(sbrc r13, 0) SF_S(rjmp 3f)
        "1:\n\t" SF_LD16S SF_MAC16S(r14, r15, r16) SF_MAC16S(r6, r7, r12) SF_MAC16S(r4, r5, r11) SF_MAC16S(r2, r3, r10)
        "3:\n\t" SF_LD16S SF_MAC16S(r14, r15, r16) SF_MAC16S(r6, r7, r12) SF_MAC16S(r4, r5, r11) SF_MAC16S(r2, r3, r10)
        SF_S(cpse r26, r18) SF_S(rjmp 1b) /* (the body is beyond a branch's reach) */
        SF_GROUP_END_U8(SF_S(rcall .Lg4))
        SF_S(subi r19, 4) SF_S(rjmp .Li16s_g4)
        ".Li16s_g2:\n\t" SF_S(cpi r19, 2) SF_S(brlo .Li16s_g1) SF_XBASE
        SF_INIT3(r4, r5, r11) SF_S(movw r2, r4) SF_S(mov r10, r11)
        "1:\n\t" SF_LD16S SF_MAC16S(r4, r5, r11) SF_MAC16S(r2, r3, r10) SF_S(cp r26, r18) SF_S(brne 1b)
        SF_GROUP_END_U8(SF_S(rcall .Lg2))
        SF_S(subi r19, 2)
        ".Li16s_g1:\n\t" SF_S(tst r19) SF_S(breq .Li16s_done) SF_XBASE SF_INIT3(r14, r15, r16)
        "1:\n\t" SF_LD16S SF_MAC16S(r14, r15, r16) SF_S(cp r26, r18) SF_S(brne 1b)
        SF_GROUP_END_U8(SF_S(rcall .Lrq1))
        ".Li16s_done:\n\t" SF_S(ret)
        ".text\n");

/* int16 inputs: V = r14..r17 row 0, r10..r13 row 1, r6..r9 row 2, r2..r5 row 3; the record
 * pointer in SRAM (sf_mlp_rec); r18 the low byte of X one past the last input (n_in < 128),
 * r19 the rows left. */
#define SF_GROUP_END_I16(...)                                                                                    \
    SF_S(movw r26, r30) SF_S(lds r30, sf_mlp_rec) SF_S(lds r31, sf_mlp_rec + 1) __VA_ARGS__                       \
    SF_S(sts sf_mlp_rec, r30) SF_S(sts sf_mlp_rec + 1, r31) SF_S(movw r30, r26)
__asm__(SF_ENTRIES(sf_dense_i16_u8, sf_dense_i16_i16, .Li16_body)
        ".section .text.sf_layer_i16,\"ax\",@progbits\n"
        ".Li16_body:\n\t" SF_LOAD(r14, r15, r16) SF_S(sts sf_mlp_rec, r14) SF_S(sts sf_mlp_rec + 1, r15) SF_S(clr r25)
        /* -128 * sum x (x signed; the sum in 24 bits, the correction in 32) */
        SF_S(movw r26, r22) SF_S(mov r19, r18) SF_S(clr r22) SF_S(clr r23) SF_S(clr r24)
        "1:\n\t" SF_S(ld r0, X+) SF_S(ld r1, X+) SF_S(add r22, r0) SF_S(adc r23, r1) SF_S(adc r24, r25)
        SF_S(sbrc r1, 7) SF_S(dec r24) SF_S(dec r19) SF_S(brne 1b)
        SF_S(clr r0) SF_S(asr r24) SF_S(ror r23) SF_S(ror r22) SF_S(ror r0) /* 128 * sum = r24:r23:r22:r0 */
        SF_S(clr r1) SF_S(clr r2) SF_S(clr r3) SF_S(clr r4)
        SF_S(sub r1, r0) SF_S(sbc r2, r22) SF_S(sbc r3, r23) SF_S(sbc r4, r24)
        SF_S(sts sf_mlp_off, r1) SF_S(sts sf_mlp_off + 1, r2) SF_S(sts sf_mlp_off + 2, r3) SF_S(sts sf_mlp_off + 3, r4)
        SF_S(mov r19, r16) SF_S(lsl r18) SF_S(lds r0, sf_mlp_x) SF_S(add r18, r0)
        ".Li16_g4:\n\t" SF_S(cpi r19, 4) SF_S(brsh 2f) SF_S(rjmp .Li16_g2) "2:\n\t" SF_XBASE
        SF_INIT4(r14, r15, r16, r17) SF_COPY4(r10, r12) SF_COPY4(r6, r8) SF_COPY4(r2, r4)
        "1:\n\t" SF_LD16 SF_MAC16(r14, r15, r16, r17) SF_MAC16(r10, r11, r12, r13) SF_MAC16(r6, r7, r8, r9)
        SF_MAC16(r2, r3, r4, r5) SF_S(cp r26, r18) SF_S(brne 1b)
        SF_GROUP_END_I16(SF_S(rcall sf_rq32) SF_S(movw r14, r10) SF_S(movw r16, r12) SF_S(rcall sf_rq32)
                         SF_S(movw r14, r6) SF_S(movw r16, r8) SF_S(rcall sf_rq32)
                         SF_S(movw r14, r2) SF_S(movw r16, r4) SF_S(rcall sf_rq32))
        SF_S(subi r19, 4) SF_S(rjmp .Li16_g4)
        ".Li16_g2:\n\t" SF_S(cpi r19, 2) SF_S(brlo .Li16_g1) SF_XBASE
        SF_INIT4(r14, r15, r16, r17) SF_COPY4(r10, r12)
        "1:\n\t" SF_LD16 SF_MAC16(r14, r15, r16, r17) SF_MAC16(r10, r11, r12, r13) SF_S(cp r26, r18) SF_S(brne 1b)
        SF_GROUP_END_I16(SF_S(rcall sf_rq32) SF_S(movw r14, r10) SF_S(movw r16, r12) SF_S(rcall sf_rq32))
        SF_S(subi r19, 2)
        ".Li16_g1:\n\t" SF_S(tst r19) SF_S(breq .Li16_done) SF_XBASE SF_INIT4(r14, r15, r16, r17)
        "1:\n\t" SF_LD16 SF_MAC16(r14, r15, r16, r17) SF_S(cp r26, r18) SF_S(brne 1b)
        SF_GROUP_END_I16(SF_S(rcall sf_rq32))
        ".Li16_done:\n\t" SF_S(ret)
        ".text\n");

/* Three layers in one call (sf_mlp.h): an entry per kind of first layer (each in its own section,
 * so only the one used is linked) puts that layer's body in Z and layer 1's in X: with the sum of
 * its inputs handed on from the 24-bit first layer's stores (.Lu8_bodys), summed anew after the
 * 32-bit one (whose stores do not keep it). The registers are saved once; the later layers'
 * arguments are pushed in the order they are popped (layer 2's y and x, layer 1's y, x, l and
 * body; l pushed again for layer 2). */
#define SF_FWD3(name, body0, body1)                                                                            \
    ".section .text." #name ",\"ax\",@progbits\n\t.global " #name "\n\t.type " #name ", @function\n" #name   \
    ":\n\t" SF_S(ldi r30, pm_lo8(body0)) SF_S(ldi r31, pm_hi8(body0)) SF_S(ldi r26, pm_lo8(body1))             \
    SF_S(ldi r27, pm_hi8(body1)) SF_S(rjmp .Lfw) ".size " #name ", .-" #name "\n\t"
__asm__(SF_FWD3(sf_mlp_forward3, .Li16s_body, .Lu8_bodys) SF_FWD3(sf_mlp_forward3_32, .Li16_body, .Lu8_body)
        ".section .text.sf_mlp_fwd3,\"ax\",@progbits\n"
        ".Lfw:\n\t" SF_PUSH_ALL
        SF_S(push r16) SF_S(push r17) SF_S(push r18) SF_S(push r19) SF_S(push r18) SF_S(push r19) SF_S(push r20)
        SF_S(push r21) SF_S(push r24) SF_S(push r25) SF_S(push r26) SF_S(push r27)
        SF_S(movw r28, r20) SF_S(clt) SF_S(icall) /* layer 0: x = in, y = a */
        SF_S(pop r31) SF_S(pop r30) SF_S(pop r25) SF_S(pop r24) SF_S(adiw r24, 10) SF_S(pop r23) SF_S(pop r22)
        SF_S(pop r29) SF_S(pop r28) SF_S(push r24) SF_S(push r25) SF_S(icall) /* layer 1: x = a, y = b (T clear) */
        SF_S(pop r25) SF_S(pop r24) SF_S(adiw r24, 10) SF_S(pop r23) SF_S(pop r22) SF_S(pop r29) SF_S(pop r28)
        SF_S(set) SF_S(rcall .Lu8_bodys) /* layer 2: x = b, y = out */
        SF_S(clr r1) SF_POP_ALL SF_S(ret)
        ".text\n");

#include <stddef.h>
_Static_assert(sizeof(sf_layer_t) == 10 && offsetof(sf_layer_t, rec) == 2 && offsetof(sf_layer_t, n_in) == 4 &&
                   offsetof(sf_layer_t, n_out) == 5,
               "the assembly loads the layer table at these offsets");

#else
/* The portable path: the same integers, the same flash layout. */
static void dots_u8(int32_t *acc, const uint8_t *wu, const uint8_t *x, uint8_t n, uint8_t n_out)
{
    for (uint8_t left = n_out; left > 0u;) {
        const uint8_t g = left >= 4u ? 4u : (left >= 2u ? 2u : 1u);
        for (uint8_t k = 0; k < g; k++) {
            acc[k] = 0;
        }
        for (uint8_t i = 0; i < n; i++) {
            for (uint8_t k = 0; k < g; k++) {
                acc[k] += (int32_t)SF_READ_U8(wu) * x[i];
                wu++;
            }
        }
        acc += g;
        left = (uint8_t)(left - g);
    }
}

/* offset: x + 32768 (the 32-bit layer's unsigned inputs), else x as it is (the 24-bit layer's) */
static void dots_i16(int32_t *acc, const uint8_t *wu, const int16_t *x, uint8_t n, uint8_t n_out, uint8_t offset)
{
    for (uint8_t left = n_out; left > 0u;) {
        const uint8_t g = left >= 4u ? 4u : (left >= 2u ? 2u : 1u);
        uint32_t u[4] = {0, 0, 0, 0};
        for (uint8_t i = 0; i < n; i++) {
            const uint32_t xu = offset ? (uint16_t)((uint16_t)x[i] ^ 0x8000u) : (uint32_t)(int32_t)x[i];
            for (uint8_t k = 0; k < g; k++) {
                u[k] += SF_READ_U8(wu) * xu;
                wu++;
            }
        }
        for (uint8_t k = 0; k < g; k++) {
            acc[k] = (int32_t)u[k];
        }
        acc += g;
        left = (uint8_t)(left - g);
    }
}

static int32_t sum_u8(const uint8_t *x, uint8_t n)
{
    uint16_t s = 0; /* <= 127 * 255 (SF_MLP_MAX_COLS) */
    for (uint8_t i = 0; i < n; i++) {
        s += x[i];
    }
    return s;
}

static int32_t sum_i16(const int16_t *x, uint8_t n)
{
    int32_t s = 0;
    for (uint8_t i = 0; i < n; i++) {
        s += x[i];
    }
    return s;
}

static uint32_t rec_bias(const uint8_t *r, uint8_t bytes)
{
    uint32_t b = (uint32_t)SF_READ_U8(r) | (uint32_t)SF_READ_U8(r + 1) << 8 | (uint32_t)SF_READ_U8(r + 2) << 16;
    return bytes == 4u ? b | (uint32_t)SF_READ_U8(r + 3) << 24 : b;
}

/* The shift of a 24-bit ReLU row's code (export/cgen.py:shift_code): 1..8 from k = 2^(8 - s),
 * 9..15 from k = 0x80 | 2^(15 - s), else k = 0xE0 + s. */
static uint8_t code_shift(uint8_t k)
{
    if (k >= 0xE0u) {
        return (uint8_t)(k - 0xE0u);
    }
    uint8_t s = k > 0x80u ? 15u : 8u;
    for (uint8_t m = k > 0x80u ? (uint8_t)(k & 0x7Fu) : k; m > 1u; m = (uint8_t)(m >> 1)) {
        s--;
    }
    return s;
}

/* One layer: the dot products of all rows (into acc), then per row the bias, the input-offset
 * correction and the requantisation to any [lo, hi]; one function for the four input/output
 * type pairs. The sums are taken modulo 2^32, or 2^24 for a 24-bit layer (acc24: its records
 * hold the bias's low 3 bytes), whose every value fits, so both give the AVR's integers. */
static void dense(const sf_layer_t *l, const void *x, void *y, uint8_t in16, uint8_t acc24, uint8_t out16)
{
    const uint8_t n_in = l->n_in, n_out = l->n_out;
    const uint8_t bias_bytes = acc24 ? 3u : 4u;
    const uint8_t code = acc24 && !out16; /* a 24-bit ReLU layer's records: the bias, one shift code */
    int32_t acc[SF_MLP_MAX_ROWS];
    int32_t off;
    if (in16) {
        off = 128 * sum_i16((const int16_t *)x, n_in);
        dots_i16(acc, l->wu, (const int16_t *)x, n_in, n_out, (uint8_t)!acc24);
    } else {
        off = 128 * sum_u8((const uint8_t *)x, n_in);
        dots_u8(acc, l->wu, (const uint8_t *)x, n_in, n_out);
    }
    const uint8_t *r = l->rec;
    for (uint8_t k = 0; k < n_out; k++) {
        uint32_t u = (uint32_t)acc[k] + rec_bias(r, bias_bytes) - (uint32_t)off; /* modulo 2^32 */
        int32_t v;
        if (acc24) { /* sign-extend the low 24 bits */
            v = (int32_t)((u & 0xFFFFFFu) ^ 0x800000u) - 0x800000;
        } else {
            v = (int32_t)u; /* two's complement (gcc): the exact sum, the exporter checked it fits */
        }
        const uint8_t shift = code ? code_shift(SF_READ_U8(r + 3)) : SF_READ_U8(r + bias_bytes);
        int16_t t = sf_requant(v, shift, l->lo, l->hi);
        if (out16) {
            ((int16_t *)y)[k] = t;
        } else {
            ((uint8_t *)y)[k] = (uint8_t)t;
        }
        r += code ? 4u : bias_bytes + 2u;
    }
}
#endif

/* On the AVR the bounds are the ones the exporter emits (ReLU [0, 255], PWM [-255, 255];
 * export/cgen.py refuses others) and the sf_dense_* functions are the assembly entries above; the
 * host build requantises to any [lo, hi]. */
#ifndef __AVR__
void sf_dense_i16_u8(const sf_layer_t *l, const int16_t *x, uint8_t *y) { dense(l, x, y, 1, 0, 0); }
void sf_dense_i16_i16(const sf_layer_t *l, const int16_t *x, int16_t *y) { dense(l, x, y, 1, 0, 1); }
void sf_dense24_i16_u8(const sf_layer_t *l, const int16_t *x, uint8_t *y) { dense(l, x, y, 1, 1, 0); }
void sf_dense24_i16_i16(const sf_layer_t *l, const int16_t *x, int16_t *y) { dense(l, x, y, 1, 1, 1); }
void sf_dense_u8_u8(const sf_layer_t *l, const uint8_t *x, uint8_t *y) { dense(l, x, y, 0, 1, 0); }
void sf_dense_u8_i16(const sf_layer_t *l, const uint8_t *x, int16_t *y) { dense(l, x, y, 0, 1, 1); }

void sf_mlp_forward3(const sf_layer_t *l, const int16_t *in, uint8_t *a, uint8_t *b, int16_t *out)
{
    sf_dense24_i16_u8(&l[0], in, a);
    sf_dense_u8_u8(&l[1], a, b);
    sf_dense_u8_i16(&l[2], b, out);
}

void sf_mlp_forward3_32(const sf_layer_t *l, const int16_t *in, uint8_t *a, uint8_t *b, int16_t *out)
{
    sf_dense_i16_u8(&l[0], in, a);
    sf_dense_u8_u8(&l[1], a, b);
    sf_dense_u8_i16(&l[2], b, out);
}
#endif
