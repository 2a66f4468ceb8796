"""field/code_identity.py: the code a run was recorded with, and what differs on replay."""

from importlib.metadata import version
from pathlib import Path

from field.code_identity import (
    DISTRIBUTIONS,
    code_differences,
    code_identity,
    source_fingerprint,
)


def _tree(root: Path) -> None:
    (root / "pkg" / "sub").mkdir(parents=True)
    (root / "pkg" / "a.py").write_text("x = 1\n")
    (root / "pkg" / "sub" / "b.py").write_text("y = 2\n")
    (root / "pkg" / "notes.txt").write_text("not source\n")


def test_the_fingerprint_follows_the_sources_and_only_them(tmp_path: Path) -> None:
    _tree(tmp_path)
    first = source_fingerprint(tmp_path, ["pkg"])
    assert len(first) == 16 and source_fingerprint(tmp_path, ["pkg"]) == first
    (tmp_path / "pkg" / "notes.txt").write_text("edited\n")
    assert source_fingerprint(tmp_path, ["pkg"]) == first  # not a .py file
    (tmp_path / "pkg" / "sub" / "b.py").write_text("y = 3\n")
    edited = source_fingerprint(tmp_path, ["pkg"])
    assert edited != first
    (tmp_path / "pkg" / "sub" / "b.py").rename(tmp_path / "pkg" / "c.py")
    assert source_fingerprint(tmp_path, ["pkg"]) not in (first, edited)  # a move counts


def test_this_process_identity_names_the_sources_and_the_libraries() -> None:
    identity = code_identity()
    assert set(identity) == {"sources", *DISTRIBUTIONS}
    assert identity["numpy"] == version("numpy") and identity["gtsam"] == version("gtsam")
    assert len(identity["sources"]) == 16


def test_differences_are_named_one_by_one() -> None:
    now = {"sources": "a" * 16, "numpy": "2.4.6", "gtsam": "4.3.0"}
    assert code_differences(dict(now), now) == []
    then = {**now, "sources": "b" * 16, "gtsam": "4.2.0"}
    changes = code_differences(then, now)
    assert changes == [
        f"the project's source files: {'b' * 16} at the run, {'a' * 16} now",
        "gtsam: 4.2.0 at the run, 4.3.0 now",
    ]
    partial = code_differences({"sources": "a" * 16}, now)
    assert partial[0] == "numpy: not recorded at the run, 2.4.6 now"
    (older,) = code_differences(None, now)
    assert "does not record the code" in older
