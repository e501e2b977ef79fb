"""``python -m calibration``: the same as ``agv-twin calibrate``."""

from calibration import main

raise SystemExit(main())
