#!/usr/bin/env python3
"""candump inspection: weldemu inspect LOG [--program P] [--plot DIR] [--json] (a thin entry point; the logic lives in weldemu)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from weldemu.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["inspect", *sys.argv[1:]]))
