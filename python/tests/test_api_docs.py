"""The API reference: pdoc builds it from the docstrings (and the type
stubs), a page per module, and every public name is on it with its
documentation. CI builds it into target/python-api; locally:

    pip install pdoc && pdoc -o api flexarm

Needs pdoc (CI installs it); skipped with the reason elsewhere, and a
failure where FLEXARM_REQUIRE_PYTHON=1."""

import importlib.util
import inspect
import os
import subprocess
import sys

import pytest

import flexarm


def test_every_public_name_is_documented_on_the_reference(tmp_path):
    if importlib.util.find_spec("pdoc") is None:
        message = "pdoc is not installed (pip install pdoc)"
        if os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1":
            pytest.fail(message)
        pytest.skip(message)
    out = subprocess.run(
        [sys.executable, "-m", "pdoc", "-o", str(tmp_path), "flexarm"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    # One public module, one page (flexarm._flexarm is private).
    pages = sorted(p.name for p in tmp_path.glob("*.html"))
    assert pages == ["flexarm.html", "index.html"], pages
    page = (tmp_path / "flexarm.html").read_text()
    for name in flexarm.__all__:
        assert f'id="{name}"' in page, name
        obj = getattr(flexarm, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            doc = inspect.getdoc(obj)
            assert doc and len(doc) > 40, f"{name} has no docstring"
            # The docstring's first words are on the page.
            first = doc.split()[:4]
            assert all(w.strip("`:.,()*") in page for w in first), (name, first)
    # The stubs' types reach the page (pdoc reads __init__.pyi).
    assert "LqrDesign" in page or "Literal" in page
