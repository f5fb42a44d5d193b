"""The provenance block every result JSON carries (:mod:`dpl_aug_env.provenance`)."""

import hashlib
import json
import re
from pathlib import Path

import pytest

from dpl_aug_env import __version__, provenance
from dpl_aug_env._jsonio import write_json
from dpl_aug_env.cli import main
from dpl_aug_env.policies.checkpoint import default_checkpoint_path

V1 = "dpl_aug_env/GarmentPickPlace-v1"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_stamp_adds_the_nine_keys_and_leaves_the_payload_alone(tmp_path):
    checkpoint = tmp_path / "model.pt"
    checkpoint.write_bytes(b"weights")
    payload = {"success_rate": 0.5, "provenance": "stale"}
    stamped = provenance.stamp(payload, command="dpl-aug x", env_id=V1, checkpoint=checkpoint)
    assert payload == {"success_rate": 0.5, "provenance": "stale"}
    block = stamped["provenance"]
    assert tuple(block) == provenance.PROVENANCE_KEYS and len(block) == 9
    assert block["command"] == "dpl-aug x" and block["env_id"] == V1
    assert block["checkpoint_sha256"] == _sha256(checkpoint)
    assert block["package_version"] == __version__
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", block["created"])
    assert set(block["kernels"]) == {"cpu", "torch_cpu_capability", "pins"}
    assert set(block["machine"]) == {"cpu", "cores", "platform", "python"}
    assert block["machine"]["cores"] >= 1
    assert stamped["success_rate"] == 0.5


def test_stamp_takes_env_and_checkpoint_hash_from_the_payload_when_not_given():
    block = provenance.stamp({"env_id": V1, "checkpoint_sha256": "ab" * 32})["provenance"]
    assert block["env_id"] == V1 and block["checkpoint_sha256"] == "ab" * 32
    block = provenance.stamp({"env_id": 3})["provenance"]
    assert block["env_id"] is None and block["checkpoint_sha256"] is None
    block = provenance.stamp({"checkpoint": {"name": "x.pt", "sha256": "cd" * 32}})["provenance"]
    assert block["checkpoint_sha256"] == "cd" * 32


def test_stamp_hashes_the_checkpoint_file_the_payload_names(tmp_path):
    checkpoint = tmp_path / "model.pt"
    checkpoint.write_bytes(b"weights")
    block = provenance.stamp({"checkpoint": str(checkpoint)})["provenance"]
    assert block["checkpoint_sha256"] == _sha256(checkpoint)
    block = provenance.stamp({"checkpoint": "runs/gone.pt"})["provenance"]
    assert block["checkpoint_sha256"] is None


def test_a_packaged_checkpoint_is_found_by_the_name_results_give_it():
    name = default_checkpoint_path(V1).name
    block = provenance.provenance(checkpoint=f"dpl_aug_env/policies/checkpoints/{name}")
    assert block["checkpoint_sha256"] == _sha256(default_checkpoint_path(V1))
    assert provenance.provenance(checkpoint="no/such.pt")["checkpoint_sha256"] is None


def test_git_state_is_the_checkout_of_the_package_or_none(monkeypatch, tmp_path):
    commit, dirty = provenance.git_state()
    if commit is not None:  # a source checkout: the commit of HEAD
        assert re.fullmatch(r"[0-9a-f]{40}", commit) and isinstance(dirty, bool)
    provenance.git_state.cache_clear()
    monkeypatch.setattr(provenance, "_PACKAGE_DIR", tmp_path / "dpl_aug_env")
    try:
        assert provenance.git_state() == (None, None)
    finally:
        provenance.git_state.cache_clear()


def test_the_recorded_command_is_quoted_for_a_shell(monkeypatch):
    monkeypatch.setattr(provenance, "_command", None)
    provenance.record_command(["evaluate", "--json", "a b.json"])
    assert provenance.current_command() == "dpl-aug evaluate --json 'a b.json'"
    monkeypatch.setattr(provenance, "_command", None)
    monkeypatch.setattr("sys.argv", ["/usr/bin/dpl-aug", "bench", "env"])
    assert provenance.current_command() == "dpl-aug bench env"
    monkeypatch.setattr("sys.argv", ["studies/x/run.py", "--seeds", "3"])
    assert provenance.current_command() == "python studies/x/run.py --seeds 3"


def test_write_json_stamps_dicts_only_when_asked(tmp_path):
    path = write_json(tmp_path / "a.json", {"x": 1.0}, env_id=V1)
    assert json.loads(path.read_text())["provenance"]["env_id"] == V1
    path = write_json(tmp_path / "b.json", {"x": 1.0}, provenance=False)
    assert json.loads(path.read_text()) == {"x": 1.0}
    path = write_json(tmp_path / "c.json", [1, 2])
    assert json.loads(path.read_text()) == [1, 2]


def _evaluate_sarnn(path: Path, *extra: str) -> dict:
    argv = ["evaluate", "--env", V1, "--policy", "sarnn", "--episodes", "1", *extra]
    assert main([*argv, "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_evaluate_json_names_its_command_env_and_default_checkpoint(tmp_path):
    path = tmp_path / "eval.json"
    payload = _evaluate_sarnn(path, "--max-steps", "2", "--garment-resolution", "5")
    block = payload["provenance"]
    assert tuple(block) == provenance.PROVENANCE_KEYS
    assert block["command"].startswith(f"dpl-aug evaluate --env {V1} --policy sarnn")
    assert block["command"].endswith(f"--json {path}")
    assert block["env_id"] == V1
    assert block["checkpoint_sha256"] == _sha256(default_checkpoint_path(V1))


@pytest.mark.slow
def test_a_whole_evaluate_episode_writes_the_provenance_block(tmp_path):
    block = _evaluate_sarnn(tmp_path / "eval.json")["provenance"]
    assert tuple(block) == provenance.PROVENANCE_KEYS
    assert block["checkpoint_sha256"] == _sha256(default_checkpoint_path(V1))
    assert block["kernels"]["torch_cpu_capability"] is not None  # the SARNN loaded torch
