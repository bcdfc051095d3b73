"""pytest imports test files without packages here ("rootdir" style), so two test files with
one basename in two folders stop the whole suite at collection (it happened once)."""
import collections
from pathlib import Path


def test_every_test_file_has_its_own_basename():
    files = sorted(Path(__file__).resolve().parent.rglob("test_*.py"))
    names = collections.Counter(f.name for f in files)
    assert len(files) > 50 and not [n for n, k in names.items() if k > 1]
