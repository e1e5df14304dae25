"""Regenerate configs/puma560.urdf from the DH table (see guidance/urdf.py)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from guidance.urdf import main  # noqa: E402

if __name__ == "__main__":
    main()
