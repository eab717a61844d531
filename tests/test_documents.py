"""The front door and the one home of measured figures.

docs/results.md is generated from benchmarks/results/*.json by benchmarks/results.py; a
figure changed in the JSON and not rendered (or edited by hand in the document) fails here.
The README starts with exactly the two commands (each one line in its own bash block) and
stays a front door: at most 7 KB, every document it names present.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import results  # noqa: E402  (benchmarks/results.py)
import results_io  # noqa: E402


def test_results_doc_is_rendered_from_the_json():
    assert (ROOT / "docs" / "results.md").read_text() == results.render(), \
        "docs/results.md is stale: run python benchmarks/results.py"


def test_every_result_file_has_its_envelope():
    files = sorted((ROOT / "benchmarks" / "results").glob("*.json"))
    assert files
    for f in files:
        e = results_io.load(f)
        for key in ("kind", "date", "machine", "command", "commit", "data"):
            assert e.get(key) not in (None, ""), f"{f.name}: no {key}"
        assert e["command"].startswith("python benchmarks/"), f.name


def test_load_refuses_a_file_without_its_envelope(tmp_path):
    f = tmp_path / "raw.json"
    f.write_text("[1, 2]")
    try:
        results_io.load(f)
    except ValueError as e:
        assert "raw.json" in str(e)
    else:
        raise AssertionError("a raw list was taken for a result")


def test_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= 7 * 1024
    blocks = re.findall(r"```(\w*)\n(.*?)```", text, re.S)
    assert [b[0] for b in blocks[:2]] == ["bash", "bash"]
    first, second = (b[1].strip() for b in blocks[:2])
    assert "\n" not in first and first.endswith("gemlab paper")
    assert "\n" not in second and "pytest" in second
    assert text.index("```bash") < text.index("\n## ")  # the commands come first
    for doc in set(re.findall(r"`?((?:docs/[\w/]+|ARCHITECTURE)\.(?:md|png))`?", text)):
        assert (ROOT / doc).exists(), doc
