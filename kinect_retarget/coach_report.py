"""Coach-mode sessions on disk: references by name, per-session reports (CSV + one-page HTML), deletion.

A session is a folder ``<sessions>/<YYYYmmdd-HHMMSS>-<exercise>/`` holding
``summary.json`` (the ``score`` JSON), ``repetitions.csv`` (one row per
repetition: times, score, every part's score and every angle's range of
motion) and ``report.html`` (scores and the key joint angles against the
reference, drawn as inline SVG: no plotting library, nothing fetched). All of
it stays on this computer; ``delete_session`` removes one for good. No bpy.
"""

from __future__ import annotations

import csv
import html
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from .core import coach
from .errors import ConfigError
from .io import read_take
from .io.manifest import world_arrays

REFERENCES = Path(__file__).resolve().parent / "models" / "references"
CMU_SOURCE = "CMU_13_29.bvh"
REFERENCE_SOURCES = {"squat": (32.0, 34.6), "twist": (4.4, 7.8), "toe_touch": (16.0, 18.2), "kick": (23.4, 26.2)}
"""Bundled exercise → the stretch (start s, end s) of ``samples/bvh/CMU_13_29.bvh`` its reference was made from
(tools/make_references.py); the coach's trainer is baked from the same stretch."""


def bundled_references() -> dict[str, Path]:
    """Reference exercises that ship with the add-on, by name."""
    return {p.stem: p for p in sorted(REFERENCES.glob("*.npz"))}


def sensor_flags(take) -> dict:
    """``{"swaps": …, "single_camera": …}`` of a take for ``coach.angle_series``: a Kinect's or mocap's.

    A take recorded in camera space was seen by one depth camera; one in
    Blender world (BVH, converted mocap) was not. Whether the sensor swaps
    left and right with its back to it is in the take's header.
    """
    return {"swaps": bool(take.header.swaps_when_back_facing),
            "single_camera": take.header.space != "blender_world"}


def load_reference(spec: str, *, start: float | None = None, end: float | None = None,
                   seated: bool = False, body: int = 0) -> coach.Reference:
    """A reference from a bundled name, a reference ``.npz``, or any take / BVH (one repetition: start–end s)."""
    bundled = bundled_references()
    if spec in bundled:
        ref = coach.Reference.load(bundled[spec])
    else:
        path = Path(spec)
        if not path.is_file():
            raise ConfigError(f"reference {spec!r} is neither a bundled exercise ({', '.join(bundled) or 'none'}) "
                              "nor a file")
        if path.suffix.lower() == ".npz":
            ref = coach.Reference.load(path)
        else:
            take = read_take(path)
            t, p, s = world_arrays(take, body)
            ref = coach.make_reference(path.stem, t, p, start, end, states=s, seated=seated,
                                       swaps=sensor_flags(take)["swaps"])
    if seated and not ref.seated:
        ref = coach.Reference(ref.name, ref.times, ref.angles, ref.fps, ref.tolerance_deg, seated=True, pose=ref.pose)
    return ref


def score_arrays(ref: coach.Reference, times: np.ndarray, positions: np.ndarray, states: np.ndarray | None = None,
                 *, swaps: bool = True, single_camera: bool = True,
                 model=None) -> tuple[dict, np.ndarray, np.ndarray]:
    """``(summary JSON, times (N,), angles (N, 15))`` of a performance: world ``positions (F, 25, 3)``, ``states``.

    ``swaps`` / ``single_camera`` as ``sensor_flags`` gives them for the take; ``model`` an optional
    learned ``coach_model.ExerciseModel`` for the overall score.
    """
    ts, a, c, pose, pose_conf = coach.angle_series(times, positions, states, ref.fps, swaps=swaps,
                                                   single_camera=single_camera, with_pose=True)
    reps = coach.score_repetitions(ref, ts, a, c, pose, pose_conf, model)
    return coach.session_summary(ref, reps), ts, a


def _number(value, digits: int) -> str:
    """A score or angle for the CSV / HTML; empty for a part or readout that could not be measured."""
    return "" if value is None else f"{value:.{digits}f}"


def write_csv(path: Path, summary: dict) -> Path:
    parts = list(coach.PARTS)
    tmp = path.with_suffix(".csv.part")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["repetition", "start_s", "end_s", "score"] + [f"{p} score" for p in parts]
                   + [f"{a} min" for a in coach.ANGLES] + [f"{a} max" for a in coach.ANGLES] + ["hint"])
        for i, r in enumerate(summary["repetitions"], 1):
            w.writerow([i, f"{r['start']:.2f}", f"{r['end']:.2f}", f"{r['score']:.1f}"]
                       + [_number(r["parts"][p], 1) for p in parts]
                       + [_number(r["rom"][a] and r["rom"][a][0], 1) for a in coach.ANGLES]
                       + [_number(r["rom"][a] and r["rom"][a][1], 1) for a in coach.ANGLES] + [r["hint"]])
    os.replace(tmp, path)
    return path


def _polyline(xs, ys, x0, x1, y0, y1, box, colour, width=1.5) -> str:
    bx, by, bw, bh = box
    sx = lambda v: bx + (v - x0) / max(x1 - x0, 1e-9) * bw
    sy = lambda v: by + bh - (v - y0) / max(y1 - y0, 1e-9) * bh
    pts = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in zip(xs, ys))
    return f'<polyline fill="none" stroke="{colour}" stroke-width="{width}" points="{pts}"/>'


def _angle_plot(name: str, ts, user, ref_curve, reps) -> str:
    w, h = 640, 120
    lo = float(min(np.min(user), np.min(ref_curve))) - 5
    hi = float(max(np.max(user), np.max(ref_curve))) + 5
    box = (40, 10, w - 50, h - 30)
    out = [f'<svg width="{w}" height="{h}" xmlns="http://www.w3.org/2000/svg">',
           f'<rect x="{box[0]}" y="{box[1]}" width="{box[2]}" height="{box[3]}" fill="#fafafa" stroke="#ccc"/>']
    for r in reps:
        x = box[0] + (r["start"] - ts[0]) / max(ts[-1] - ts[0], 1e-9) * box[2]
        out.append(f'<line x1="{x:.1f}" y1="{box[1]}" x2="{x:.1f}" y2="{box[1] + box[3]}" stroke="#bbb" '
                   'stroke-dasharray="3,3"/>')
    out.append(_polyline(ts, ref_curve, ts[0], ts[-1], lo, hi, box, "#2a9d8f", 1.2))
    out.append(_polyline(ts, user, ts[0], ts[-1], lo, hi, box, "#e76f51"))
    out.append(f'<text x="{box[0]}" y="{h - 5}" font-size="11">{html.escape(name)} (°): '
               'performer in orange, reference in green; dashed lines start repetitions</text>')
    out.append(f'<text x="2" y="{box[1] + 10}" font-size="10">{hi:.0f}</text>'
               f'<text x="2" y="{box[1] + box[3]}" font-size="10">{lo:.0f}</text></svg>')
    return "".join(out)


def write_html(path: Path, summary: dict, ref: coach.Reference, ts: np.ndarray, angles: np.ndarray) -> Path:
    """A one-page report: score per repetition and part, hints, the key angles against the reference."""
    reps = summary["repetitions"]
    rows = "".join(
        f"<tr><td>{i}</td><td>{r['start']:.1f}–{r['end']:.1f} s</td><td><b>{r['score']:.0f}</b></td>"
        + "".join(f"<td>{_number(r['parts'][p], 0) or '—'}</td>" for p in coach.PARTS)
        + f"<td>{html.escape(r['hint'])}</td></tr>"
        for i, r in enumerate(reps, 1))
    head = "".join(f"<th>{html.escape(p)}</th>" for p in coach.PARTS)
    # The reference replayed along the alignment, for the plots.
    idx, _rep = coach.align_offline(ref, angles) if len(angles) else (np.zeros(0, int), None)
    key = np.argsort(ref.weights)[::-1][:4]
    plots = "".join(_angle_plot(coach.ANGLES[k], ts, angles[:, k], ref.angles[idx, k], reps) for k in key)
    body = f"""<!doctype html><html><head><meta charset="utf-8"><title>Coach report: {html.escape(ref.name)}</title>
<style>body{{font-family:sans-serif;max-width:900px;margin:2em auto}}td,th{{padding:2px 6px;border-bottom:1px solid #ddd;font-size:12px}}</style>
</head><body><h1>{html.escape(ref.name)}: {summary['overall']:.0f} / 100</h1>
<p>{len(reps)} repetitions, score spread {summary.get('spread', 0):.1f}. Advice: <b>{html.escape(summary['hint'])}</b>
A dash marks a part the camera did not see well enough to score.</p>
<table><tr><th>#</th><th>when</th><th>score</th>{head}<th>hint</th></tr>{rows}</table>
<h2>Key joint angles</h2>{plots}
<p style="font-size:11px;color:#666">Angles are measured in the body's own frame from a single depth camera:
see docs/EVALUATION.md for the accuracy this allows. Generated {time.strftime('%Y-%m-%d %H:%M')} and kept only on
this computer.</p></body></html>"""
    tmp = path.with_suffix(".html.part")
    tmp.write_text(body, encoding="utf-8")
    os.replace(tmp, path)
    return path


def save_session(folder: Path, ref: coach.Reference, summary: dict, ts: np.ndarray, angles: np.ndarray,
                 *, take: Path | None = None) -> Path:
    """Write a session folder (summary.json, repetitions.csv, report.html and a copy of the take)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in ref.name)
    out = Path(folder) / f"{stamp}-{safe}"
    n = 1
    while out.exists():
        n += 1
        out = Path(folder) / f"{stamp}-{safe}-{n}"
    out.mkdir(parents=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    write_csv(out / "repetitions.csv", summary)
    write_html(out / "report.html", summary, ref, ts, angles)
    if take is not None and Path(take).is_file():
        shutil.copy2(take, out / Path(take).name)
    return out


def list_sessions(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).glob("*") if (p / "summary.json").is_file())


def delete_session(path: Path) -> None:
    """Remove one session folder and everything in it (only folders this module wrote)."""
    path = Path(path)
    if not (path / "summary.json").is_file():
        raise ConfigError(f"{path} is not a coach session folder (no summary.json); nothing deleted")
    shutil.rmtree(path)
