"""The robot's I/O contract: the one place that says what the Python side and the firmware share.

* the **observation**: a list of named features (unit, range, integer encoding, and how the
  firmware computes it), composed from the input groups an env config chooses
  (``observation.features``), in the spirit of highway-env's observation types;
* the **timing**, tick and PWM scales the env and the firmware agree on;
* the **board** (pins, timers) and the **chip's limits**;
* the **integer S-path parameters**, derived from the S-path and env configs.

Python code reads these objects; the firmware gets them as generated headers
(:mod:`sonarfollow.codegen`), committed under ``firmware/sonarfollow/src/generated/`` and checked by
``python -m sonarfollow.codegen --check`` (the firmware build runs it and stops on a
difference; ``--write`` regenerates). Adding an observation input is one :class:`Feature` kind
here (its Python computation in :meth:`InputState.raw`) plus its C computation
(``SF_FEAT_<KIND>`` in ``firmware/sonarfollow/src/sf_inputs.h``).
"""

from sonarfollow.contract.board import *  # noqa: F401,F403  (the contract is read as one namespace)
from sonarfollow.contract.board import __all__ as _board_all
from sonarfollow.contract.features import *  # noqa: F401,F403
from sonarfollow.contract.features import __all__ as _features_all

__all__ = [*_board_all, *_features_all]
