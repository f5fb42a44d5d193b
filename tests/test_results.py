"""results/: its index lists every file, and every JSON says where it came from."""

import json
import re
from pathlib import Path

from dpl_aug_env.provenance import PROVENANCE_KEYS

RESULTS = Path(__file__).parent.parent / "results"
INDEX = RESULTS / "README.md"
ROW = re.compile(r"^\| `([^`]+)` \|")


def _files() -> list[str]:
    paths = (p for p in RESULTS.rglob("*") if p.is_file() and p != INDEX)
    return sorted(p.relative_to(RESULTS).as_posix() for p in paths)


def _listed() -> list[str]:
    return [m[1] for line in INDEX.read_text().splitlines() if (m := ROW.match(line))]


def test_the_index_lists_every_file_once():
    listed = _listed()
    assert sorted(set(_files()) - set(listed)) == []
    assert sorted({p for p in listed if listed.count(p) > 1}) == []


def test_every_file_the_index_lists_exists():
    assert [p for p in _listed() if not (RESULTS / p).is_file()] == []


def test_the_index_reads_its_rows():
    assert ROW.match("| `evaluate/expert.json` | expert | `dpl-aug evaluate` |")[1] == (
        "evaluate/expert.json"
    )
    assert ROW.match("`evaluate/expert.json` in prose") is None


def _provenance_faults(rel: str, value: object) -> list[str]:
    if not isinstance(value, dict):
        return [f"{rel}: no provenance block"]
    block = value.get("provenance")
    if not isinstance(block, dict):
        return [f"{rel}: no provenance block"]
    faults = []
    if tuple(block) != PROVENANCE_KEYS:
        faults.append(f"{rel}: keys {list(block)}")
    commit, digest = block.get("git_commit"), block.get("checkpoint_sha256")
    if commit is not None and not re.fullmatch(r"[0-9a-f]{40}", str(commit)):
        faults.append(f"{rel}: git_commit {commit!r}")
    if digest is not None and not re.fullmatch(r"[0-9a-f]{64}", str(digest)):
        faults.append(f"{rel}: checkpoint_sha256 {digest!r}")
    if block.get("command") is not None and not isinstance(block["command"], str):
        faults.append(f"{rel}: command {block['command']!r}")
    return faults


def test_every_json_carries_the_nine_provenance_keys():
    jsons = [p for p in _files() if p.endswith(".json")]
    assert len(jsons) > 100  # the walk found the results
    faults = []
    for rel in jsons:
        try:
            value = json.loads((RESULTS / rel).read_text())
        except json.JSONDecodeError as error:
            faults.append(f"{rel}: not JSON ({error})")
            continue
        faults += _provenance_faults(rel, value)
    assert faults == []


def test_the_provenance_check_names_what_is_wrong():
    good = dict.fromkeys(PROVENANCE_KEYS)
    assert _provenance_faults("a.json", {"provenance": good}) == []
    assert _provenance_faults("a.json", {"x": 1}) == ["a.json: no provenance block"]
    assert _provenance_faults("a.json", [1]) == ["a.json: no provenance block"]
    short = {k: None for k in PROVENANCE_KEYS if k != "created"}
    assert _provenance_faults("a.json", {"provenance": short})[0].startswith("a.json: keys")
    bad = {**good, "git_commit": "abc", "checkpoint_sha256": "xyz"}
    assert _provenance_faults("a.json", {"provenance": bad}) == [
        "a.json: git_commit 'abc'",
        "a.json: checkpoint_sha256 'xyz'",
    ]
