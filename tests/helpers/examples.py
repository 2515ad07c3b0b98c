"""The example scripts under examples/ as the tests see them."""
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
PAPER = EXAMPLES / "paper"


def load_example_module(path):
    """Import the script at ``path`` (e.g. ``PAPER / "report.py"``) as a module named after
    its file, without running its ``if __name__ == "__main__"`` block."""
    path = Path(path)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
