"""``python -m sonarfollow.codegen [--check | --write]``."""

import sys

from sonarfollow.codegen.headers import main

sys.exit(main())
