/* Integer S-path follower; mirrors agents/s_path.py step for step (see there for the maths). */
#include "sf_spath.h"

#include "sf_config.h"
#include "sf_spath_params.h"

static int32_t s_last_fwd, s_last_lat;
static uint8_t s_have_last;
static uint8_t s_since_seen;
static uint16_t s_search_s;   /* Q10 position along the search path, 1024 = end */
static int8_t s_search_side;
static uint8_t s_searching;

void sf_spath_reset(void)
{
    s_have_last = 0;
    s_since_seen = 255;
    s_searching = 0;
    s_search_side = 1;
    s_search_s = 1024;
}

uint32_t sf_isqrt32(uint32_t x)
{
    uint32_t r = 0, bit = (uint32_t)1 << 30;
    while (bit > x) {
        bit >>= 2;
    }
    while (bit) {
        if (x >= r + bit) {
            x -= r + bit;
            r = (r >> 1) + bit;
        } else {
            r >>= 1;
        }
        bit >>= 2;
    }
    return r;
}

static int32_t clamp32(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

uint8_t sf_triangulate(int32_t dl, int32_t dr, int32_t *fwd, int32_t *lat)
{
    const int32_t b = SF_SP_BASELINE_MM;
    if (dl <= 0 || dr <= 0) {
        return 0;
    }
    /* |cos a| <= 1  <=>  |B^2 + dL^2 - dR^2| <= 2 B dL */
    int32_t num = b * b + dl * dl - dr * dr;
    if (num > 2 * b * dl || num < -2 * b * dl) {
        return 0;
    }
    int32_t l = (dr * dr - dl * dl) / (2 * b);
    int32_t c = b / 2 - l; /* dL cos a */
    int32_t f2 = dl * dl - c * c;
    if (f2 <= 0) {
        return 0;
    }
    *fwd = (int32_t)sf_isqrt32((uint32_t)f2);
    *lat = l;
    return 1;
}

/* detection from the latest readings, as SPathAgent.detect */
static uint8_t detect(uint16_t tl, uint16_t tr, int32_t *fwd, int32_t *lat)
{
    uint8_t left = tl != SF_NO_ECHO, right = tr != SF_NO_ECHO;
    int32_t dl = ((int32_t)tl * SF_SP_TICK_UM) / 1000, dr = ((int32_t)tr * SF_SP_TICK_UM) / 1000;
    if (left != right) {
        int32_t d = left ? dl : dr;
        *fwd = (d * SF_SP_SINGLE_COS_Q10) >> 10;
        *lat = ((d * SF_SP_SINGLE_SIN_Q10) >> 10) * (left ? 1 : -1);
        return 1;
    }
    if (!left) {
        return 0;
    }
    if (!sf_triangulate(dl, dr, fwd, lat)) {
        return 0;
    }
    int32_t al = *lat < 0 ? -*lat : *lat;
    return (uint8_t)(al * 1024 <= *fwd * SF_SP_TAN_HALF_CONE_Q10);
}

/* cubic path from the origin to (xf, yf, 0) with tangent length k (mm): tangent and second
 * derivative at s (Q10), in mm */
static void search_derivs(int32_t s, int32_t *dx, int32_t *dy, int32_t *ddx, int32_t *ddy)
{
    const int32_t xf = SF_SP_SEARCH_X_MM, yf = SF_SP_SEARCH_Y_MM * s_search_side;
    const int32_t k = 1414; /* path_gain * hypot(search point) */
    const int32_t ax = k - 3 * xf, ay = -3 * yf, bx = k; /* theta_f = 0, theta_i = 0 */
    int32_t s2 = (s * s) >> 10;                           /* Q10 */
    int32_t da = 3 * s2 - 2 * s, db = 3 * s2 - 4 * s + 1024;
    *dx = (3 * s2 * xf + ax * da + bx * db) >> 10;
    *dy = (3 * s2 * yf + ay * da) >> 10;
    *ddx = (6 * s * xf + ax * (6 * s - 2048) + bx * (6 * s - 4096)) >> 10;
    *ddy = (6 * s * yf + ay * (6 * s - 2048)) >> 10;
}

static void search(int32_t *v, int32_t *w)
{
    if (!s_searching || s_search_s >= 1024) {
        if (s_searching) {
            s_search_side = (int8_t)-s_search_side;
        }
        s_searching = 1;
        s_search_s = 0;
    }
    int32_t dx, dy, ddx, ddy;
    search_derivs(s_search_s, &dx, &dy, &ddx, &ddy);
    int32_t speed2 = dx * dx + dy * dy; /* mm^2 */
    int32_t speed = (int32_t)sf_isqrt32((uint32_t)speed2);
    if (speed < 1) {
        speed = 1;
    }
    *v = SF_SP_SEARCH_V_MM_S;
    /* kappa = (x'y'' - y'x'') / |p'|^3 ; w = v kappa (mrad/s) */
    int32_t cross = (dx * ddy - dy * ddx) / speed; /* mm */
    *w = (*v * 1000 / speed) * cross / speed;
    s_search_s = (uint16_t)(s_search_s + (uint16_t)((SF_SP_SEARCH_V_MM_S * SF_SP_PERIOD_MS * 1024 / 1000) / speed));
}

void sf_spath_step(uint16_t tl, uint16_t tr, int16_t pwm[2])
{
    int32_t fwd = 0, lat = 0, v, w;
    uint8_t seen = detect(tl, tr, &fwd, &lat);
    if (seen) {
        s_last_fwd = fwd;
        s_last_lat = lat;
        s_have_last = 1;
        s_since_seen = 0;
        s_searching = 0;
    } else {
        if (s_since_seen < 255) {
            s_since_seen++;
        }
        if (s_since_seen <= SF_SP_HOLD_PERIODS && s_have_last) {
            fwd = s_last_fwd;
            lat = s_last_lat;
            seen = 1;
        }
    }
    if (!seen) {
        search(&v, &w);
    } else {
        int32_t d = (int32_t)sf_isqrt32((uint32_t)(fwd * fwd + lat * lat));
        if (d < 1) {
            d = 1;
        }
        int32_t pull = d > SF_SP_SAFETY_MM ? d - SF_SP_SAFETY_MM : 0; /* remaining distance */
        int32_t xf = fwd * pull / d, yf = lat * pull / d;
        v = clamp32(SF_SP_SPEED_GAIN * pull, 0, SF_SP_VMAX_MM_S);
        int32_t k = (int32_t)sf_isqrt32((uint32_t)(xf * xf + yf * yf));
        if (k < 50) {
            k = 50;
        }
        if (v == 0) {
            w = 2000 * lat / (fwd > 1 ? fwd : 1); /* face the leader */
        } else {
            /* kappa(0) = (6 yf - 2 k sin(los)) / k^2, sin(los) = lat / d */
            int32_t t = 6 * yf - 2 * k * lat / d; /* mm */
            w = (v * t / k) * 1000 / k;             /* mrad/s */
        }
    }
    w = clamp32(w, -SF_SP_WMAX_MRAD_S, SF_SP_WMAX_MRAD_S);
    /* inverse kinematics: wheel rad/s * 1000 = (v - c w / 1000) * 1000 / r */
    int32_t wl = (v - SF_SP_HALF_TRACK_MM * w / 1000) * 1000 / SF_SP_WHEEL_R_MM;
    int32_t wr = (v + SF_SP_HALF_TRACK_MM * w / 1000) * 1000 / SF_SP_WHEEL_R_MM;
    int32_t pl = (wl * SF_SP_PWM_PER_RAD_S_Q8 / 1000) >> 8;
    int32_t pr = (wr * SF_SP_PWM_PER_RAD_S_Q8 / 1000) >> 8;
    int32_t big = pl < 0 ? -pl : pl;
    int32_t br = pr < 0 ? -pr : pr;
    if (br > big) {
        big = br;
    }
    if (big > 255) { /* keep the turn ratio when saturating */
        pl = pl * 255 / big;
        pr = pr * 255 / big;
    }
    pl += wl > 0 ? SF_SP_PWM_ROLL : (wl < 0 ? -SF_SP_PWM_ROLL : 0);
    pr += wr > 0 ? SF_SP_PWM_ROLL : (wr < 0 ? -SF_SP_PWM_ROLL : 0);
    pwm[0] = (int16_t)clamp32(pl, -255, 255);
    pwm[1] = (int16_t)clamp32(pr, -255, 255);
}
