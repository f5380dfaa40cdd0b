"""The shipped assembly files (YAML).  ``ASSEMBLY_DIR`` is where they are installed."""
from pathlib import Path

ASSEMBLY_DIR = Path(__file__).resolve().parent
