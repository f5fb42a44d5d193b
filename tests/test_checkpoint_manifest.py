"""The manifest of the packaged checkpoints: it lists exactly the shipped files, by their bytes."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from dpl_aug_env.policies.checkpoint import (
    CHECKPOINT_DIR,
    MANIFEST_PATH,
    PACKAGED_CHECKPOINTS,
    ManifestError,
    PackagedCheckpoint,
    file_sha256,
    load_checkpoint,
    load_manifest,
    packaged_checkpoint,
    packaged_checkpoints,
)

REPO = Path(__file__).resolve().parents[1]


def test_the_manifest_lists_exactly_the_packaged_files():
    names = [entry.name for entry in packaged_checkpoints()]
    assert sorted(names) == sorted(p.name for p in CHECKPOINT_DIR.glob("*.pt"))
    assert len(names) <= 3


def test_each_packaged_file_has_the_manifest_sha256_and_env_id():
    for entry in packaged_checkpoints():
        assert entry.verify() == entry.path
        assert file_sha256(entry.path) == entry.sha256
        assert load_checkpoint(entry.path).env_id == entry.env_id


def test_every_default_checkpoint_is_in_the_manifest():
    manifest = load_manifest()
    for env_id, name in PACKAGED_CHECKPOINTS.items():
        assert name in manifest, env_id
    v1 = manifest[PACKAGED_CHECKPOINTS["dpl_aug_env/GarmentPickPlace-v1"]]
    assert v1.env_id == "dpl_aug_env/GarmentPickPlace-v1"
    assert manifest[PACKAGED_CHECKPOINTS["dpl_aug_env/GarmentPickPlace-v0"]].env_id.endswith("v0")


def test_each_headline_figure_is_the_value_in_its_result_file():
    for entry in packaged_checkpoints():
        source = REPO / entry.headline["result_file"]
        assert source.is_file(), f"{entry.name}: {source} is missing"
        value = json.loads(source.read_text())
        for part in entry.headline["key"].split("."):
            value = value[int(part)] if isinstance(value, list) else value[part]
        assert value == pytest.approx(entry.headline["value"]), entry.name
        assert f"{round(100 * entry.headline['value'])} %" in entry.headline["text"]


def test_each_entry_names_the_commands_that_make_it():
    for entry in packaged_checkpoints():
        assert entry.commands and all(c.startswith(("dpl-aug ", "python ")) for c in entry.commands)
    v1 = packaged_checkpoint("sarnn_garment_v1_points240.pt")
    assert any(c.startswith("dpl-aug recipe v1-default") for c in v1.commands)
    assert v1.wall_time_min["total"] == pytest.approx(
        sum(v for k, v in v1.wall_time_min.items() if k != "total")
    )


def test_an_unknown_name_lists_the_packaged_ones():
    with pytest.raises(ManifestError, match=r"no packaged checkpoint 'sarnn_garment_v1\.pt'.*"
                       r"sarnn_garment_v1_points240\.pt"):  # fmt: skip
        packaged_checkpoint("sarnn_garment_v1.pt")


def _manifest_copy(tmp_path, edit) -> Path:
    payload = json.loads(MANIFEST_PATH.read_text())
    edit(payload)
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps(payload))
    return path


def test_a_manifest_entry_without_its_sha256_is_refused(tmp_path):
    path = _manifest_copy(tmp_path, lambda m: m["checkpoints"][0].pop("sha256"))
    with pytest.raises(ManifestError, match=r"entry 'sarnn_garment_v1_points240\.pt' lacks "
                       r"\['sha256'\]"):  # fmt: skip
        load_manifest(path)


def test_a_malformed_sha256_or_a_duplicate_is_refused(tmp_path):
    def bad_sha(m):
        m["checkpoints"][1]["sha256"] = "ABC"

    with pytest.raises(ManifestError, match="sha256 must be 64 lower-case hex digits, got 'ABC'"):
        load_manifest(_manifest_copy(tmp_path, bad_sha))
    path = _manifest_copy(tmp_path, lambda m: m["checkpoints"].append(m["checkpoints"][0]))
    with pytest.raises(ManifestError, match=r"sarnn_garment_v1_points240\.pt is listed twice"):
        load_manifest(path)


def test_a_missing_or_corrupt_manifest_is_refused(tmp_path):
    with pytest.raises(ManifestError, match="no checkpoint manifest at"):
        load_manifest(tmp_path / "nope.json")
    (tmp_path / "broken.json").write_text('{"format": ')
    with pytest.raises(ManifestError, match="is not valid JSON"):
        load_manifest(tmp_path / "broken.json")
    (tmp_path / "other.json").write_text('{"format": "something else"}')
    with pytest.raises(ManifestError, match="is not a checkpoint manifest"):
        load_manifest(tmp_path / "other.json")


def test_a_file_whose_bytes_changed_fails_its_check(tmp_path, monkeypatch):
    import dpl_aug_env.policies.checkpoint as checkpoint

    entry = load_manifest()["sarnn_garment_v0.pt"]
    shutil.copy(entry.path, tmp_path / entry.name)
    with open(tmp_path / entry.name, "ab") as file:
        file.write(b"\0")
    monkeypatch.setattr(checkpoint, "CHECKPOINT_DIR", tmp_path)
    expected = re.escape(f"differs from the manifest's {entry.sha256}")
    with pytest.raises(ManifestError, match=expected):
        entry.verify()
    (tmp_path / entry.name).unlink()
    with pytest.raises(ManifestError, match=r"lists sarnn_garment_v0\.pt, but .* is missing"):
        PackagedCheckpoint(**{**entry.__dict__}).verify()


def test_a_checkpoint_no_longer_packaged_says_where_to_find_it():
    from dpl_aug_env.policies.checkpoint import RETIRED_CHECKPOINTS

    assert len(RETIRED_CHECKPOINTS) == 6
    assert not set(RETIRED_CHECKPOINTS) & {e.name for e in packaged_checkpoints()}
    where = r"bf52335:dpl_aug_env/policies/checkpoints/sarnn_garment_v1\.pt"
    message = rf"no longer packaged; restore it with git show {where}"
    with pytest.raises(FileNotFoundError, match=message):
        load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1.pt")


def test_every_command_of_the_manifest_parses_with_today_s_command_line():
    """The commands are today's (a retired checkpoint they start from is restored first)."""
    import shlex

    from dpl_aug_env.cli import build_parser
    from dpl_aug_env.policies.checkpoint import RETIRED_CHECKPOINTS

    stand_in = str(CHECKPOINT_DIR / "sarnn_garment_v1_fast.pt")
    for entry in packaged_checkpoints():
        for command in entry.commands:
            words = shlex.split(command)
            assert words[0] == "dpl-aug", command
            words = [
                stand_in if Path(word).name in RETIRED_CHECKPOINTS else word for word in words[1:]
            ]
            build_parser().parse_args(words)  # exits (SystemExit) on an unknown option
