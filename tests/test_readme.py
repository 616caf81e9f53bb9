"""The README's library example (and the getting-started page's) runs as written."""

import doctest
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("page", ["README.md", "docs/getting-started.md"])
def test_the_library_example_runs_and_prints_what_the_page_says(page):
    result = doctest.testfile(
        str(ROOT / page), module_relative=False, optionflags=doctest.NORMALIZE_WHITESPACE
    )
    assert result.attempted >= 10, f"{page} has no library example ({result.attempted} lines)"
    assert result.failed == 0, f"{page}: {result.failed} example lines printed something else"
