"""``eval all`` sections beyond the turning filter: the paper's Fig. 8 ablation, coach mode, the classifier.

* ``ablation`` — only retarget / + turning filter and smoothing / + filter + IK
  on the Mixamo fixture (needs bpy): yaw error, direction fidelity against the true
  segments, foot skate against the true contacts, contact precision/recall and
  jitter, on simulated takes (turning: 131_03; squats and jumps: 13_29) and on
  the real KERAAL takes (no ground truth for the body there: fidelity against
  the Kinect's own segments, jitter).
* ``coach`` — repetition counts, score spread, view independence and wrong
  executions (``kinect_retarget.evaluation.coach_eval``).
* ``coach_uiprmd`` — the coach against a plain DTW on real correct and incorrect
  clinical repetitions (UI-PRMD, ``../shared/data/ui_prmd``; skipped without
  it), per movement on subjects s06–s10 (``kinect_retarget.evaluation.coach_uiprmd``); with
  ``--coach-model`` also the coach with that learned model.
* ``actions`` — the classifier's cross-validation on the committed manifest,
  never splitting a take or a source stretch, and how many windows of motions
  it was not trained on it rejects.
* ``classifier_msr`` — cross-subject accuracy on the real Kinect v1 skeletons
  of MSR Action3D (``../shared/data/msr_action3d``; skipped without it): one
  label per file, odd subjects train and even subjects test, 5-fold by
  subject, and an ablation of what each feature and training change adds.
"""

from __future__ import annotations

import numpy as np

from ..core import actions, metrics
from ..core.coords import camera_pose_for
from ..core.pipeline import PerformerPipeline, PipelineSettings
from ..core.retarget import bind_preset, forward_kinematics
from ..core.simulator import truth_yaw_offset
from ..core.skeleton import J
from ..errors import ConfigError
from ..evaluation import coach_eval, coach_uiprmd
from ..io import read_take
from ..io.bvh import simulate_bvh
from ..io.manifest import build_dataset, read_manifest
from . import from_checkout
from .classify import cross_validate, entry_predictions, report
from .eval import EvalContext, SectionResult, register_section

# (label, turning filter, IK, jitter smoothing): the filter stage includes the jitter smoother (docs/DESIGN.md#the-chain).
CONFIGS = (("only retarget", False, False, "none"), ("+ filter", True, False, "one_euro"),
           ("+ filter + IK", True, True, "one_euro"))
SIM_TAKES = (("turning (131_03)", "bvh/131_03.bvh", None), ("squats and jumps (13_29)", "bvh/CMU_13_29.bvh", None))


def _bone_directions(rig, local, root):
    """World directions ``(F, M, 3)`` of every mapped bone (head → head of its lead bone) and the segment pairs."""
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
            writer = PoseWriter(obj, rig.rest.bone_names, driven=rig.driven_names,
                                root_bone=rig.bone_map.get(rig.preset.root_bone) if rig.preset.root_bone else None)
            local, root, contacts = IK.run_take(ikr, writer, res)
            IK.remove_ik(obj)
        dirs, heads = _bone_directions(rig, local, root)
        row = {}
        present = np.isfinite(res.input_joints[:, J["SpineBase"]]).all(-1)
        if truth is not None:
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
    if not (ctx.samples / "bvh" / coach_eval.CMU_13_29).is_file():
        return SectionResult("", skipped="samples/bvh/CMU_13_29.bvh is missing")
    result = coach_eval.run(ctx.samples, seeds=ctx.seeds[:2])
    return SectionResult(coach_eval.table(result), result)


@register_section("coach_uiprmd", "coach mode on UI-PRMD: correct vs incorrect per movement, coach and plain DTW "
                                  "(ROC AUC, s06-s10), hint agreement; needs ../shared/data/ui_prmd")
def section_coach_uiprmd(ctx: EvalContext) -> SectionResult:

    root = ctx.samples.parent.parent / "shared" / "data" / "ui_prmd"
    if not (root / "kinect_pos").is_dir():
        return SectionResult("", skipped=f"UI-PRMD is not here ({root}): research-use data, kept outside the "
                                         "project; nothing to measure on a fresh clone")
    result = coach_uiprmd.run(root, model=ctx.coach_model)
    return SectionResult(coach_uiprmd.table(result), result)


@register_section("actions", "action classifier: cross-validation by source stretch on the committed manifest")
def section_actions(ctx: EvalContext) -> SectionResult:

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
    unknown = unknown_rejection(ds)
    lines.append(f"unknown motions: {unknown['rejected']} of {unknown['windows']} windows "
                 f"({unknown['share'] * 100:.1f} %) rejected, five models each trained without three of the "
                 f"{len(set(ds.labels))} actions and shown those")
    rep["unknown"] = unknown
    lines += ["", f"trade-off of the novelty margin (the bundled model uses {actions.NOVELTY_MARGIN:g}):",
              "| novelty margin | unknown windows rejected | held-out windows correct | accepted windows correct |",
              "|---|---|---|---|"]
    curve = []
    for margin in NOVELTY_CURVE:
        r = rep if margin == actions.NOVELTY_MARGIN else cross_validate(ds, by="group", folds=2, novelty_margin=margin)
        u = unknown if margin == actions.NOVELTY_MARGIN else unknown_rejection(ds, novelty_margin=margin)
        acc = r["accepted_accuracy"]
        curve.append({"margin": margin, "unknown_rejected": u["share"], "accuracy": r["accuracy"],
                      "accepted_accuracy": acc})
        lines.append(f"| {margin:g} | {u['share'] * 100:.1f} % | {r['accuracy'] * 100:.1f} % | "
                     + (f"{acc * 100:.1f} % |" if acc is not None else "– |"))
    rep["novelty_curve"] = curve
    return SectionResult("\n".join(lines), rep)


NOVELTY_CURVE = (1.0, 1.25, 1.5, 1.6, 1.75, 2.0, 2.5)
"""Novelty margins the ``actions`` section measures (unknown motions rejected against known windows kept)."""


def unknown_rejection(ds, **train_kwargs) -> dict:
    """Share of windows of actions a model was not trained on that it rejects.

    The actions (sorted by name) are dealt into five sets of three
    (``labels[k::5]``); each model trains on every window of the other actions
    and is shown every window of its three (docs/EVALUATION.md §6).
    """

    labels = sorted(set(map(str, ds.labels)))
    rejected = total = 0
    per_set = []
    for k in range(5):
        unseen = labels[k::5]
        out = np.isin(ds.labels, unseen)
        model = actions.train(ds.features[~out], ds.labels[~out], **train_kwargs)
        pred, _, _ = model.predict(ds.features[out])
        r = sum(p is None for p in pred)
        per_set.append({"unseen": unseen, "rejected": int(r), "windows": int(out.sum())})
        rejected += r
        total += int(out.sum())
    return {"rejected": int(rejected), "windows": int(total), "share": rejected / max(total, 1), "sets": per_set}


MSR_FOLDER = "msr_action3d"
MSR_MANIFEST = "actions/msr_action3d.json"
MSR_TRAIN, MSR_TEST = ("s01", "s03", "s05", "s07", "s09"), ("s02", "s04", "s06", "s08", "s10")
MSR_SETTINGS = {"window": 4.0, "augment": 4, "bags": 20, "C": 30.0, "gamma_factor": 0.03, "novelty_margin": 5.0,
                "whole": True}
"""Settings for MSR Action3D, chosen by 5-fold cross-validation over the odd (training) subjects only; the even
subjects never took part in the choice. Window 2.5/3/4/6 s or the whole file, augmentation x4/x8, C 3/10/30/100,
gamma factor 0.03/0.1/0.3, novelty margin 2/3/4/5/6, vote share 0.4/0.5/0.6, camera tilt of the augmented
copies 0/5/10/15/20° (``actions.TILT_DEG``), one model on x8/x16/x24/x40 copies or 5/10/20 SVMs averaged over
draws of 2/4/8 copies (``bags``: the mean CV and its spread over ten augmentation seeds; docs/EVALUATION.md §6)."""
MSR_TORSO = {"normalise_size": "torso"}
"""Feature option of the rows before the limb-bone body size: the previous size measure (the torso line)."""
MSR_NO_TILT = {"tilt_deg": 0.0}
"""Augmentation option of the rows before the camera tilt was added to the augmented copies."""
MSR_BEFORE_COPIES = 4
"""Augmented copies per file of the rows before eight were chosen."""
MSR_SINGLE_COPIES = 8
"""Augmented copies per file of the single model before the bagged one (issue 23's third round)."""
MSR_DRAWS = (0, 1, 2, 3, 4)
"""Augmentation seeds the last changes are measured over: one draw of the random copies moves the odd→even
figure by up to three files, more than the changes themselves (docs/EVALUATION.md §6)."""
MSR_DTW_WEIGHT = 0.2
"""Weight of the DTW nearest-neighbour model fused into the final model in the last ablation row
(``classify --dtw-weight``): of 0.1/0.2/0.3/0.5/1 the best on the odd subjects' CV, where it ties the SVM alone
(134 of 143 files on seeds 0–2), so the final model does not use it (docs/EVALUATION.md §6)."""
MSR_PREVIOUS = {"C": 10.0, "gamma_factor": 0.1, "novelty_margin": 3.0}
"""The SVM settings the same cross-validation chose before the angle covariance and whole-file windows."""


def _msr_rows():
    """(name, window s, augment copies, augment options, mirror, whole, feature groups, feature options, svm
    kwargs) of the ablation."""

    every = actions.FEATURE_GROUPS
    v2 = tuple(g for g in every if g != "angle_cov")
    old = ("stats", "descriptors")
    s, prev = MSR_SETTINGS, MSR_PREVIOUS
    width = {"C": prev["C"], "gamma_factor": prev["gamma_factor"], "novelty_margin": 2.0}  # 2: the default then
    tuned = {"C": s["C"], "gamma_factor": s["gamma_factor"], "novelty_margin": s["novelty_margin"]}
    plain = {"gamma_factor": 1.0, "novelty_margin": 2.0}
    w, a, a4, a8 = s["window"], s["augment"], MSR_BEFORE_COPIES, MSR_SINGLE_COPIES
    bagged = {**tuned, "bags": s["bags"]}
    t = MSR_TORSO
    flat = MSR_NO_TILT
    before = {"C": s["C"], "gamma_factor": s["gamma_factor"], "novelty_margin": 3.0}
    return (
        ("version 1 features (statistics + descriptors), 1.5 s", 1.5, 0, flat, False, False, old, t, plain),
        ("+ thirds and joint angles", 1.5, 0, flat, False, False, v2, t, plain),
        (f"+ RBF width tuned by CV on odd subjects (C {prev['C']:g}, gamma factor {prev['gamma_factor']:g})",
         1.5, 0, flat, False, False, v2, t, width),
        (f"+ window {w:g} s (whole action)", w, 0, flat, False, False, v2, t, width),
        (f"+ time warp / trim / turn / size augmentation x{a4}", w, a4, flat, False, False, v2, t, width),
        (f"+ novelty margin {prev['novelty_margin']:g} (version 2)", w, a4, flat, False, False, v2, t, prev),
        ("+ angle covariance", w, a4, flat, False, False, every, t, prev),
        ("+ the whole file as one window", w, a4, flat, False, True, every, t, prev),
        (f"+ C {s['C']:g}, gamma factor {s['gamma_factor']:g} re-tuned by CV on odd subjects (version 3)",
         w, a4, flat, False, True, every, t, before),
        ("+ body size from the eight limb bones instead of the torso line",
         w, a4, flat, False, True, every, {}, before),
        (f"+ novelty margin {s['novelty_margin']:g} re-tuned by CV on odd subjects (version 4)",
         w, a4, flat, False, True, every, {}, tuned),
        (f"+ camera tilt up to ±{actions.TILT_DEG:g}° in the augmented copies",
         w, a4, {}, False, True, every, {}, tuned),
        (f"+ {a8} augmented copies instead of {a4}", w, a8, {}, False, True, every, {}, tuned),
        (f"+ {s['bags']} SVMs on {s['bags']} draws of {a} copies, averaged into one model (final)",
         w, a * s["bags"], {}, False, True, every, {}, bagged),
        ("final without size normalisation", w, a * s["bags"], {}, False, True, every, {"normalise_size": False},
         bagged),
        ("final without facing normalisation", w, a * s["bags"], {}, False, True, every,
         {"normalise_facing": False}, bagged),
        ("final + mirrored copies (left-handed performers)", w, a * s["bags"], {}, True, True, every, {}, bagged),
        (f"final + DTW nearest neighbour on the joint-angle sequences, fused with weight {MSR_DTW_WEIGHT:g}",
         w, a * s["bags"], {}, False, True, every, {}, {**bagged, "dtw_weight": MSR_DTW_WEIGHT}),
    )


def _group_columns(groups) -> np.ndarray:

    return np.array([i for i, n in enumerate(actions.feature_names()) if actions.feature_group(n) in groups])


def _novelty_within(cols: np.ndarray) -> np.ndarray:
    """Positions, within the column subset ``cols``, of the columns the full model's novelty gate measures."""

    return np.flatnonzero(np.isin(cols, actions.novelty_columns()))


def msr_split_accuracy(ds, train_subjects, test_subjects, groups=None, bags: int = 1, **train_kwargs):
    """``(report, model)``: one label per file of the test subjects from a model of the train subjects
    (``bags``: that many SVMs averaged over draws of the copies)."""

    cols = None
    if groups is not None:
        cols = _group_columns(groups)
        train_kwargs.setdefault("novelty_cols", _novelty_within(cols))
    train_part = ds.subset(np.isin(ds.subjects, train_subjects))
    test_part = ds.subset(np.isin(ds.subjects, test_subjects) & ~ds.augmented)
    if cols is not None and len(cols) < ds.features.shape[1]:
        train_part.features = train_part.features[:, cols]
        test_part.features = test_part.features[:, cols]
    model = actions.train(train_part.features, train_part.labels, references=~train_part.augmented,
                          bags=train_part.bags(bags), sequences=train_part.sequences, **train_kwargs)
    _ids, true, pred = entry_predictions(model, test_part)
    return report(true, pred, sorted(set(true)), unit="files"), model


def _msr_dataset(entries, cache: dict, key: tuple, copies: int, sequences: bool = False):
    """The MSR dataset of ``key`` = (window s, augment options, mirror, whole, feature options, seed) with at
    least ``copies`` augmented copies per file. With one window per file (``whole``) the first n copies of a
    larger build are the n copies a build of n makes (each file's generator draws them in order), so rows that
    differ only in the number of copies share one build and take ``ds.copy <= n``; windows of a longer file
    draw one after the other, so without ``whole`` each number of copies is its own build. ``sequences``: with
    the windows' sequences (a fused row)."""

    window, aug_opts, mirror, whole, opts, seed = key
    if not whole:
        key = (*key, copies)
    if (key not in cache or int(cache[key].copy.max(initial=0)) < copies
            or (sequences and cache[key].sequences is None)):
        cache[key] = build_dataset(entries, actions.WindowConfig(length=window), augment=copies, seed=seed,
                                   mirror=mirror, feature_options=dict(opts), augment_options=dict(aug_opts),
                                   whole=whole, sequences=sequences)
    return cache[key]


def _msr_draws(entries, cache: dict) -> tuple[list[dict], list[str]]:
    """The last changes of the ablation over the augmentation seeds ``MSR_DRAWS``: odd-subject CV and odd→even."""

    s = MSR_SETTINGS
    svm = {"C": s["C"], "gamma_factor": s["gamma_factor"], "novelty_margin": s["novelty_margin"]}
    config = actions.WindowConfig(length=s["window"])
    most = s["augment"] * s["bags"]
    variants = (("version 4 (x4, no tilt)", MSR_BEFORE_COPIES, MSR_NO_TILT, 1),
                (f"+ tilt ±{actions.TILT_DEG:g}° (x4)", MSR_BEFORE_COPIES, {}, 1),
                (f"+ x{MSR_SINGLE_COPIES} copies", MSR_SINGLE_COPIES, {}, 1),
                (f"+ {s['bags']} SVMs on draws of {s['augment']} copies, averaged (final)", most, {}, s["bags"]))
    rows, lines = [], [f"| over augmentation seeds {', '.join(map(str, MSR_DRAWS))} | 5-fold CV on the odd subjects: "
                       "mean (files per seed) | odd→even: mean (files per seed) |", "|---|---|---|"]
    for name, copies, aug_opts, bags in variants:
        cv_files, test_files = [], []
        for seed in MSR_DRAWS:
            key = (s["window"], tuple(sorted(aug_opts.items())), False, True, (), seed)
            ds = _msr_dataset(entries, cache, key, most if not aug_opts else copies)
            ds = ds.subset(ds.copy <= copies)
            odd = ds.subset(np.isin(ds.subjects, MSR_TRAIN))
            cv = cross_validate(odd, by="subject", folds=5, config=config, per="entry", bags=bags, **svm)
            rep, _model = msr_split_accuracy(ds, MSR_TRAIN, MSR_TEST, bags=bags, **svm)
            cv_files.append(round(cv["accuracy"] * cv["windows"]))
            test_files.append(round(rep["accuracy"] * rep["windows"]))
            n_cv, n_test = cv["windows"], rep["windows"]
        rows.append({"change": name, "cv_odd_files": cv_files, "odd_even_files": test_files, "cv_of": n_cv,
                     "odd_even_of": n_test, "cv_odd": float(np.mean(cv_files)) / n_cv,
                     "odd_even": float(np.mean(test_files)) / n_test})
        lines.append(f"| {name} | {rows[-1]['cv_odd'] * 100:.2f} % ({' '.join(map(str, cv_files))} of {n_cv}) | "
                     f"{rows[-1]['odd_even'] * 100:.2f} % ({' '.join(map(str, test_files))} of {n_test}) |")
    return rows, lines


@register_section("classifier_msr", "action classifier across people: MSR Action3D (real Kinect v1), odd subjects "
                                    "train, even test; 5-fold by subject; ablation")
def section_classifier_msr(ctx: EvalContext) -> SectionResult:

    folder = ctx.samples.parent.parent / "shared" / "data" / MSR_FOLDER
    manifest = ctx.samples / MSR_MANIFEST
    if not folder.is_dir():
        return SectionResult("", skipped=f"{folder} is not present (MSR Action3D is research-only data kept in "
                                         f"../shared, never in the repository)")
    entries = read_manifest(manifest)
    lines = ["| change | odd→even files correct | rejected | 5-fold CV on the odd subjects |", "|---|---|---|---|"]
    rows = []
    cache: dict = {}
    final_rep = final_ds = None

    def key_of(window, aug_opts, mirror, whole, opts):
        return window, tuple(sorted(aug_opts.items())), mirror, whole, tuple(sorted(opts.items())), 0

    need: dict = {}
    fused = set()
    for _name, window, aug, aug_opts, mirror, whole, _groups, opts, svm in _msr_rows():
        key = key_of(window, aug_opts, mirror, whole, opts)
        need[key] = max(need.get(key, 0), aug)
        if svm.get("dtw_weight"):
            fused.add(key)
    for name, window, aug, aug_opts, mirror, whole, groups, opts, svm in _msr_rows():
        key = key_of(window, aug_opts, mirror, whole, opts)
        ds = _msr_dataset(entries, cache, key, need[key], sequences=key in fused)
        ds = ds.subset(ds.copy <= aug)
        rep, _model = msr_split_accuracy(ds, MSR_TRAIN, MSR_TEST, groups=groups, **svm)
        odd = ds.subset(np.isin(ds.subjects, MSR_TRAIN))
        extra = {}
        if groups != actions.FEATURE_GROUPS:
            cols = _group_columns(groups)
            odd.features = odd.features[:, cols]
            extra["novelty_cols"] = _novelty_within(cols)
        cv_odd = cross_validate(odd, by="subject", folds=5, config=actions.WindowConfig(length=window),
                                per="entry", **svm, **extra)
        rows.append({"change": name, "accuracy": rep["accuracy"], "rejected": rep["rejected"], "files": rep["windows"],
                     "cv_odd": cv_odd["accuracy"]})
        lines.append(f"| {name} | {rep['accuracy'] * 100:.1f} % of {rep['windows']} | {rep['rejected']} | "
                     f"{cv_odd['accuracy'] * 100:.1f} % |")
        if "(final)" in name:
            final_rep, final_ds = rep, ds
    s = MSR_SETTINGS
    config = actions.WindowConfig(length=s["window"])
    cv = cross_validate(final_ds, by="subject", folds=5, config=config, per="entry", C=s["C"],
                        gamma_factor=s["gamma_factor"], novelty_margin=s["novelty_margin"], bags=s["bags"])
    out = [f"odd subjects train, even test (final settings: the whole file as one window, {s['bags']} SVMs averaged "
           f"over draws of x{s['augment']} augmentation tilted up to ±{actions.TILT_DEG:g}°, C {s['C']:g}, "
           f"gamma factor {s['gamma_factor']:g}, "
           f"novelty margin {s['novelty_margin']:g}): "
           f"{final_rep['accuracy'] * 100:.1f} % of "
           f"{final_rep['windows']} files ({final_rep['rejected']} rejected); plain SVM baseline 81.1 %",
           "recall: " + ", ".join(f"{k} {v * 100:.0f} %" for k, v in final_rep["recall"].items()),
           f"5-fold by subject (all ten): {cv['accuracy'] * 100:.1f} % of {cv['windows']} files "
           f"({cv['rejected']} rejected)", "", *lines]
    draws, draw_lines = _msr_draws(entries, cache)
    out += ["", *draw_lines]
    return SectionResult("\n".join(out), {"odd_even": final_rep, "cv_by_subject": cv, "ablation": rows,
                                          "draws": draws, "settings": s})
