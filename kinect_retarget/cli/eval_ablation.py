"""``eval all`` sections beyond the turning filter: the paper's Fig. 8 ablation, coach mode, the classifier.

* ``ablation`` — only retarget / + turning filter and smoothing / + filter + IK
  on the Mixamo fixture (needs bpy): yaw error, direction fidelity against the true
  segments, foot skate against the true contacts, contact precision/recall and
  jitter, on simulated takes (turning: 131_03; squats and jumps: 13_29) and on
  the real KERAAL takes (no ground truth for the body there: fidelity against
  the Kinect's own segments, jitter).
* ``coach`` — repetition counts, score spread, view independence and wrong
  executions (``kinect_retarget.evaluation.coach_eval``).
* ``actions`` — the classifier's cross-validation on the committed manifest,
  never splitting a take or a source stretch.
"""

from __future__ import annotations

import numpy as np

from ..core.coords import camera_pose_for
from .eval import EvalContext, SectionResult, register_section

# (label, turning filter, IK, jitter smoothing): the filter stage includes the jitter smoother (docs/DESIGN.md#the-chain).
CONFIGS = (("only retarget", False, False, "none"), ("+ filter", True, False, "one_euro"),
           ("+ filter + IK", True, True, "one_euro"))
SIM_TAKES = (("turning (131_03)", "bvh/131_03.bvh", None), ("squats and jumps (13_29)", "bvh/CMU_13_29.bvh", None))


def _bone_directions(rig, local, root):
    """World directions ``(F, M, 3)`` of every mapped bone (head → head of its lead bone) and the segment pairs."""
    from ..core.retarget import forward_kinematics

    rest = rig.rest
    ri = None
    if rig.preset.root_bone:
        name = rig.bone_map.get(rig.preset.root_bone, rig.preset.root_bone)
        ri = rest.bone_names.index(name) if name in rest.bone_names else None
    pose = forward_kinematics(rest, local, root, ri)
    om = rest.object_matrix
    heads = pose[..., :3, 3] @ om[:3, :3].T + om[:3, 3]
    ylen = np.linalg.norm(rest.tails - rest.heads, axis=-1)
    tails = (pose[..., :3, 3] + pose[..., :3, 1] * ylen[:, None]) @ om[:3, :3].T + om[:3, 3]
    dirs = []
    for m, b in enumerate(rig.mapped):
        lb = rig.lead_bones[m]
        end = heads[:, lb] if lb >= 0 else tails[:, b]
        dirs.append(end - heads[:, b])
    return np.stack(dirs, axis=1), heads


def _segment_directions(rig, joints):
    out = []
    for base, lead in zip(rig.base_joints, rig.lead_joints):
        out.append(joints[:, lead[0]] - joints[:, base[0]])
    return np.stack(out, axis=1)


def _angle_deg(a, b):
    na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    ok = (na > 1e-6) & (nb > 1e-6) & np.isfinite(na) & np.isfinite(nb)
    cos = np.where(ok, (a * b).sum(-1) / np.where(ok, na * nb, 1.0), np.nan)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _run_configs(obj, rig, take, truth):
    """Every configuration on one take: a row of figures each."""
    from ..blender.rig import ik as IK
    from ..blender.rig.pose import PoseWriter
    from ..core import metrics
    from ..core.pipeline import PerformerPipeline, PipelineSettings
    from ..core.skeleton import J

    t, p, s = take.arrays()
    camera = camera_pose_for(take.header, p, s)
    feet_names = [rig.bone_map.get(n, n) for n in rig.preset.foot_bones.values()]
    feet = [rig.rest.bone_names.index(n) for n in feet_names if n in rig.rest.bone_names]
    rows = {}
    for label, use_filter, use_ik, smoothing in CONFIGS:
        pipe = PerformerPipeline(rig, PipelineSettings(use_filter=use_filter, smoothing=smoothing,
                                                       swaps_when_back_facing=take.header.swaps), camera=camera)
        res = pipe.run(t, p, s)
        local, root, contacts = res.quats, res.root_location, None
        if use_ik:
            IK.remove_ik(obj)
            ikr = IK.IKRig(obj, rig)
            ikr.setup()
            writer = PoseWriter(obj, rig.rest.bone_names, driven=rig.mapped_names,
                                root_bone=rig.bone_map.get(rig.preset.root_bone) if rig.preset.root_bone else None)
            local, root, contacts = IK.run_take(ikr, writer, res)
            IK.remove_ik(obj)
        dirs, heads = _bone_directions(rig, local, root)
        row = {}
        present = np.isfinite(res.input_joints[:, J["SpineBase"]]).all(-1)
        if truth is not None:
            from ..core.simulator import truth_yaw_offset

            row["yaw"] = metrics.yaw_error(res.yaw_deg[present], truth["yaw_deg"][present],
                                           offset_deg=truth_yaw_offset(truth))
            seg = _segment_directions(rig, truth["joints"])
            row["fidelity_vs_truth_deg"] = float(np.nanmedian(_angle_deg(dirs, seg)[present]))
            skate = [metrics.foot_skate(t, heads[:, f], truth["contacts"][:, k]) for k, f in enumerate(feet[:2])]
            row["foot_skate_m_s"] = float(np.mean(skate))
            if contacts is not None:
                sc = [metrics.contact_scores(contacts[:, k], truth["contacts"][:, k]) for k in range(2)]
                row["contact_precision"] = float(np.mean([c["precision"] for c in sc]))
                row["contact_recall"] = float(np.mean([c["recall"] for c in sc]))
        seg_in = _segment_directions(rig, res.input_joints)
        row["fidelity_vs_input_deg"] = float(np.nanmedian(_angle_deg(dirs, seg_in)[present]))
        # Jitter of the driven bones' heads (fingers, which only follow the hand, left out).
        row["jitter_m"] = float(metrics.jitter(heads[present][:, rig.mapped]))
        rows[label] = row
    return rows


def _fmt(v, f=".1f"):
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, f)


@register_section("ablation", "only retarget / + filter / + filter + IK (paper Fig. 8) on simulated and real takes")
def section_ablation(ctx: EvalContext) -> SectionResult:
    try:
        import bpy  # noqa: F401
    except ImportError:
        return SectionResult("", skipped="needs the bpy module (run with a bpy venv: make eval)")
    from ..blender.rig.rest import rest_data
    from ..errors import ConfigError
    from . import from_checkout
    from ..core.retarget import bind_preset
    from ..io.bvh import simulate_bvh
    from ..io import read_take

    try:  # the repository's test rigs: importable when eval runs in the repository root
        make_fixture = from_checkout("test_blend.make_fixtures").make_fixture
    except ConfigError:
        return SectionResult("", skipped="test_blend/ (the fixture rigs) is not importable")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = make_fixture("mixamo", with_mesh=False)
    rest = rest_data(obj)
    rig, _ = bind_preset(rest)
    data, lines = {}, []
    header = ("| take | configuration | yaw median° | yaw p95° | fidelity vs truth° | fidelity vs input° "
              "| foot skate m/s | contact P / R | jitter mm |")
    lines += [header, "|" + "---|" * 9]
    for name, clip, _ in SIM_TAKES:
        path = ctx.samples / clip
        if not path.is_file():
            continue
        take, truth = simulate_bvh(path, camera_yaw_deg=0.0, seed=ctx.seeds[0], noise=ctx.noise)
        data[name] = _run_configs(obj, rig, take, truth)
    for code in ("CTK", "ELK", "RTK"):
        path = ctx.samples / "keraal" / f"G3-Kinect-{code}-P1T1-Unknown-C-0.txt"
        if path.is_file():
            data[f"KERAAL {code} (real)"] = _run_configs(obj, rig, read_take(path), None)
    for name, rows in data.items():
        for label, r in rows.items():
            yaw = r.get("yaw", {})
            cp = (f"{r['contact_precision']:.2f} / {r['contact_recall']:.2f}" if "contact_precision" in r else "—")
            lines.append(f"| {name} | {label} | {_fmt(yaw.get('median'))} | {_fmt(yaw.get('p95'))} | "
                         f"{_fmt(r.get('fidelity_vs_truth_deg'))} | {_fmt(r['fidelity_vs_input_deg'])} | "
                         f"{_fmt(r.get('foot_skate_m_s'), '.3f')} | {cp} | {_fmt(r['jitter_m'] * 1000, '.2f')} |")
    return SectionResult("\n".join(lines), data)


@register_section("coach", "coach mode: repetitions, score spread, camera angle, wrong executions (ROC AUC)")
def section_coach(ctx: EvalContext) -> SectionResult:
    from ..evaluation import coach_eval

    if not (ctx.samples / "bvh" / coach_eval.CMU_13_29).is_file():
        return SectionResult("", skipped="samples/bvh/CMU_13_29.bvh is missing")
    result = coach_eval.run(ctx.samples, seeds=ctx.seeds[:2])
    return SectionResult(coach_eval.table(result), result)


@register_section("actions", "action classifier: cross-validation by source stretch on the committed manifest")
def section_actions(ctx: EvalContext) -> SectionResult:
    from ..io.manifest import build_dataset, read_manifest
    from .classify import cross_validate

    manifest = ctx.samples / "actions" / "manifest.json"
    if not manifest.is_file():
        return SectionResult("", skipped=f"{manifest} is missing")
    ds = build_dataset(read_manifest(manifest))
    rep = cross_validate(ds, by="group", folds=2)
    conf = np.array(rep["confusion"])
    no_reject = np.trace(conf[:, :-1]) / max(conf[:, :-1].sum(), 1)
    lines = [f"accuracy {rep['accuracy'] * 100:.1f} % of {rep['windows']} held-out windows "
             f"({rep['rejected']} rejected as 'none of these'); among accepted windows "
             f"{no_reject * 100:.1f} % correct",
             "| true \\ predicted | " + " | ".join(rep["columns"]) + " |", "|---|" + "---|" * len(rep["columns"])]
    for lab, row in zip(rep["labels"], rep["confusion"]):
        lines.append(f"| {lab} | " + " | ".join(str(v) for v in row) + " |")
    lines.append("not evaluable (a single take or stretch, train only): " + ", ".join(rep["train_only"]))
    rep["accepted_accuracy"] = float(no_reject)
    return SectionResult("\n".join(lines), rep)
