"""dev/same_numbers.py: the comparison of two recorded folders, by hand (recording runs is not tested here)."""

from __future__ import annotations

import importlib.util
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sn():
    spec = importlib.util.spec_from_file_location("same_numbers", ROOT / "dev" / "same_numbers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def write(folder: pathlib.Path, name: str, rows: list[dict], clusters: list[dict] | None = None) -> None:
    (folder / name).mkdir(parents=True)
    header = list(rows[0])
    lines = [",".join(header)] + [",".join(str(r[c]) for c in header) for r in rows]
    (folder / name / "metrics.csv").write_text("\n".join(lines) + "\n")
    if clusters is not None:
        (folder / name / "clusters.jsonl").write_text("".join(json.dumps(c) + "\n" for c in clusters))


def test_compare_and_relative_differences_by_hand(tmp_path, sn) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    write(
        a,
        "run",
        [{"epoch": 1, "q_loss": 2.0, "vae_loss": 1.0, "wall_time": 5.0, "time_sac": 1.0}],
        [{"epoch": 1, "alp": [0.5]}],
    )
    # wall and phase times differ: not results; q_loss differs by 0.5 of 2.5; a new column and a new key
    write(b, "run", [{"epoch": 1, "q_loss": 2.5, "vae_loss": 1.0, "wall_time": 9.0, "time_sac": 3.0, "extra": 1}],
          [{"epoch": 1, "alp": [0.5], "room_counts": [[1]]}])  # fmt: skip
    problems = sn.compare(a, b)
    assert problems == ["run epoch 1 q_loss: reference 2.0, new 2.5"]
    assert sn.relative_differences(a, b) == {"epoch": 0.0, "q_loss": pytest.approx(0.2), "vae_loss": 0.0}
    assert sn.compare(a, a) == []


def test_compare_refuses_lost_columns_and_keys(tmp_path, sn) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    write(a, "run", [{"epoch": 1, "q_loss": 2.0}], [{"epoch": 1, "alp": [0.5], "probs": [1.0]}])
    write(b, "run", [{"epoch": 1}], [{"epoch": 1, "alp": [0.5]}])
    assert sn.compare(a, b) == ["run: columns only in the reference ['q_loss']"]
    assert sn.compare_clusters("run", a / "run" / "clusters.jsonl", b / "run" / "clusters.jsonl") == [
        "run clusters.jsonl epoch 1: keys only in the reference ['probs']"
    ]
