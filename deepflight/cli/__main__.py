"""``python -m deepflight.cli COMMAND``: the same as ``deepflight COMMAND``."""
import sys

from deepflight.cli import main

sys.exit(main())
