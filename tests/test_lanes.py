"""The test lanes (tests/conftest.py): every module names one, and a test that names its
own is in that lane alone."""

from __future__ import annotations

import ast
from pathlib import Path
from types import ModuleType

import pytest

from tests.conftest import LANES, module_lane

pytestmark = pytest.mark.fast

TESTS = Path(__file__).resolve().parent


def _module(**attributes: object) -> ModuleType:
    module = ModuleType("tests.example")
    module.__dict__.update(attributes)
    return module


def test_a_module_names_one_lane() -> None:
    assert module_lane(_module(pytestmark=pytest.mark.slow)) == "slow"
    both = [pytest.mark.filterwarnings("ignore"), pytest.mark.browser]
    assert module_lane(_module(pytestmark=both)) == "browser"
    with pytest.raises(pytest.UsageError, match=r"tests.example must name one lane.*none"):
        module_lane(_module())
    with pytest.raises(pytest.UsageError, match=r"tests.example must name one lane.*fast.*slow"):
        module_lane(_module(pytestmark=[pytest.mark.fast, pytest.mark.slow]))


def _lane_written_in(path: Path) -> list[str]:
    """The lanes a module-level ``pytestmark = …`` of ``path`` names."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets
        ):
            names = {a.attr for a in ast.walk(node.value) if isinstance(a, ast.Attribute)}
            return sorted(names & set(LANES))
    return []


def test_every_test_file_names_its_lane() -> None:
    files = sorted(TESTS.rglob("test_*.py"))
    assert len(files) > 50
    unmarked = [str(f.relative_to(TESTS)) for f in files if len(_lane_written_in(f)) != 1]
    assert unmarked == [], "add `pytestmark = pytest.mark.fast` (or slow, browser)"


CONFTEST = "from tests.conftest import pytest_collection_modifyitems  # noqa: F401\n"
INI = "[pytest]\nmarkers =\n    fast: f\n    slow: s\n    browser: b\n"


def test_a_slow_test_of_a_fast_module_is_in_the_slow_lane_alone(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makeini(INI)
    pytester.makepyfile(
        test_mixed="""
        import pytest
        pytestmark = pytest.mark.fast
        def test_quick(): pass
        @pytest.mark.slow
        def test_long(): pass
        """
    )
    for selection, passed in (
        ("fast", "test_quick"),
        ("not slow and not browser", "test_quick"),
        ("slow", "test_long"),
    ):
        result = pytester.runpytest_inprocess("-m", selection, "-v", "--strict-markers")
        result.assert_outcomes(passed=1, deselected=1)
        result.stdout.fnmatch_lines([f"*::{passed} PASSED*"])


def test_a_module_without_a_lane_stops_the_run(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makeini(INI)
    pytester.makepyfile(test_unmarked="def test_something(): pass\n")
    result = pytester.runpytest_inprocess()
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*test_unmarked must name one lane*"])
