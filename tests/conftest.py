import sys
from pathlib import Path

# tests/helpers.py is imported as `helpers` by the tests.
sys.path.insert(0, str(Path(__file__).parent))
