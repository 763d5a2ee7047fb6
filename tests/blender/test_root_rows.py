"""The root table's fast path (docs/EVALUATION.md §8): rows scored in persistent Blender workers from one
pipeline run per take, cached by rig, take and code, give exactly the rows of the plain path (one
``score_bake`` per IK setting, in this process).

A short real take (Labanotation Ges01, its first frames) on the generated ``mixamo`` fixture; the same take
with a truth beside it (the simulator rows' path); a file that is not a take (a row saying why).
"""

from __future__ import annotations

import math
import shutil

import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.cli import eval_root, eval_rows  # noqa: E402
from kinect_retarget.core.skeleton import Take  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

FRAMES = 20


def _same(a, b) -> bool:
    """Equal, NaN equal to NaN (the rows are compared value for value, not within a tolerance)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    work = tmp_path_factory.mktemp("root_rows")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    make_fixtures.make_fixture("mixamo")
    rig = work / "fixture_mixamo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(rig), check_existing=False)
    full = read_take(SAMPLES / "labanotation" / "Ges01_wavehand.csv")
    take = write_krec(work / "short.krec", Take(full.header, full.frames[:FRAMES]))
    sim = work / "sim_short.krec"
    shutil.copyfile(take, sim)
    write_krec(eval_root.truth_take_path(sim), Take(full.header, full.frames[1:FRAMES + 1]))
    bad = work / "bad.csv"
    bad.write_text("not,a,take\n1,2\n")
    takes = [("short", take), ("sim/short", sim), ("bad", bad)]
    return work, [("mixamo", rig)], takes


def test_worker_rows_are_the_plain_rows_and_a_rerun_bakes_nothing(setup, capsys):
    work, rigs, takes = setup
    cache = eval_rows.RowCache(work / "rows")
    rows = eval_rows.bounds_rows(rigs, takes, cache=cache, jobs=2)
    assert [(r["rig"], r["take"]) for r in rows] == [("mixamo", t) for t, _ in takes]
    for row, (_, path) in zip(rows[:2], takes[:2]):
        plain = {"ik_off": eval_root.plain(eval_root.score_bake(rigs[0][1], path, use_ik=False)),
                 "ik_on": eval_root.plain(eval_root.score_bake(rigs[0][1], path, use_ik=True))}
        assert row["ik_off"]["frames"] == FRAMES and row["ik_on"]["frames"] == FRAMES
        assert _same({k: row[k] for k in ("ik_off", "ik_on")}, plain), (row, plain)
    assert "median_m" in rows[1]["ik_on"] and "median_m" not in rows[0]["ik_on"]  # the truth path ran
    assert "skipped" in rows[2]["ik_off"] and rows[2]["ik_off"]["skipped"]  # says why it did not bake
    assert "Did not bake:" in eval_root.root_table(rows)
    capsys.readouterr()

    again = eval_rows.bounds_rows(rigs, takes, cache=eval_rows.RowCache(work / "rows"), jobs=2)
    assert "3 cached, 0 to bake" in capsys.readouterr().out
    assert _same(again, rows)


def test_the_row_key_follows_the_rig_the_take_and_its_truth(setup):
    work, rigs, takes = setup
    cache = eval_rows.RowCache(work / "keys")
    rig, (take, sim) = rigs[0][1], (takes[0][1], takes[1][1])
    assert cache.key(rig, take) == eval_rows.RowCache(work / "keys").key(rig, take)
    assert cache.key(rig, take) != cache.key(rig, sim)  # same bytes, but one has a truth beside it
    other = work / "other.blend"
    shutil.copyfile(rig, other)
    with open(other, "ab") as fh:
        fh.write(b"\0")
    assert cache.key(other, take) != cache.key(rig, take)
