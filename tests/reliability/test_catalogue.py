"""The reliability catalogue is complete, every entry points at tests that exist, and the README lists it."""

from __future__ import annotations

import re
from pathlib import Path

from tests.reliability.catalogue import BEGIN, CATALOGUE, END, markdown

ROOT = Path(__file__).resolve().parents[2]
# the bad inputs the project promises a clear error for (issue text), each a catalogue entry
REQUIRED = ("truncated PNG", "velodyne file whose size", "calib without P3", "label line of 14 fields", "NaN in a label",
            "split list naming a frame", "different sizes", "schema version", "killed writer", "corrupt (truncated) "
            "checkpoint", "checkpoint of another architecture", "disparity map of the wrong shape",
            "params of the wrong type", "unknown param key", "result file with 15 fields")  # fmt: skip


def test_at_least_twenty_bad_inputs_and_the_required_ones() -> None:
    assert len(CATALOGUE) >= 20
    assert len({b.what for b in CATALOGUE}) == len(CATALOGUE)
    for needle in REQUIRED:
        assert any(needle in b.what for b in CATALOGUE), needle


def test_every_named_test_exists() -> None:
    for bad in CATALOGUE:
        assert bad.tests, bad.what
        for ref in bad.tests:
            path, _, name = ref.partition("::")
            source = (ROOT / path).read_text()
            assert re.search(rf"^def {name}\(", source, re.M), f"{bad.what}: {ref} does not exist"


def test_readme_lists_the_catalogue() -> None:
    readme = (ROOT / "README.md").read_text()
    assert BEGIN in readme and END in readme, "README lacks the bad-input catalogue"
    start = readme.index(BEGIN)
    assert readme[start : readme.index(END) + len(END)] == markdown(), \
        "README's bad-input list is stale: python -m tests.reliability.catalogue prints it"  # fmt: skip
