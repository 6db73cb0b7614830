"""Model cards written from a training run's own outputs, so no figure is typed by hand.

Sources: the ONNX file (its ``armor.*`` metadata: hash, config, data, digest; its size), the
run directory (``config.json`` with the options, ``log.csv``, ``curves.png``, the checkpoint's
step, epoch and wall time) and the JSON files of ``armor-train measure``. The closed-loop
figures (collision-free successes, holds, baselines) are the evaluation's
(``armor-train eval``, docs/evaluation.md) and live in docs/results.md; the card points there.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from armor_runtime.core.errors import InputError

from ..machine import cpu_name

#: log.csv columns shown in the card's learning-curve table.
CURVE_COLUMNS = ("epoch", "step", "seconds", "train_l1", "train_kl", "val_l1_prior", "val_kl", "val_l1_blind",
                 "blind_gap", "diversity_cm")


def _onnx_meta(path: Path) -> dict[str, str]:
    import onnx

    try:
        m = onnx.load(str(path), load_external_data=False)
    except Exception as e:  # onnx raises DecodeError and others for a bad file
        raise InputError(f"{path}: not a readable ONNX model ({type(e).__name__})") from None
    return {p.key: p.value for p in m.metadata_props}


def train_command(options: dict) -> str:
    """The ``armor-train train`` command line that reproduces a run's options."""
    parts = ["armor-train train", options["data"], "--out", options["out"], "--config", options["config"],
             "--sensor", options["sensor"], "--epochs", str(options["epochs"]), "--seed", str(options["seed"])]
    for key, flag in (("max_steps", "--max-steps"), ("max_minutes", "--max-minutes"), ("val_every", "--val-every"),
                      ("train_samples", "--train-samples"), ("constellation", "--constellation"),
                      ("init", "--init")):
        if options.get(key) is not None:
            parts += [flag, str(options[key])]
    if options.get("follow"):
        parts.append("--follow")
    for k, v in sorted((options.get("overrides") or {}).items()):
        parts += ["--set", f"{k}={json.dumps(v)}"]
    return " ".join(parts)


def _fmt(v: str) -> str:
    try:
        x = float(v)
    except ValueError:
        return v
    return f"{x:.4g}"


def curve_rows(log: Path, max_rows: int = 12) -> list[dict]:
    rows = list(csv.DictReader(log.open())) if log.is_file() else []
    if len(rows) > max_rows:  # evenly spaced, always with the last
        idx = sorted({round(i * (len(rows) - 1) / (max_rows - 1)) for i in range(max_rows)})
        rows = [rows[i] for i in idx]
    return rows


def run_history(run: Path) -> list[dict]:
    """The training history the run's checkpoint carries (every run that led to it), or []."""
    ck = run / "last.pt"
    if not ck.is_file():
        return []
    import torch

    try:
        return list(torch.load(ck, map_location="cpu", weights_only=False).get("history", []))
    except Exception:  # a card without a history is still a card; a broken checkpoint is not this tool's to judge
        return []


def gate_lines(g: dict) -> list[str]:
    """The v2 gate figures of ``measure --gates`` (policy/gates.py): each chunk's row, then each gate's
    verdict with what it missed by."""
    names = [k for k, v in g.items() if isinstance(v, dict) and not k.startswith("gate_")]
    lines = [f"Gate figures on {g['rows']} validation avoidance rows (z = 0 chunk; `blind`: every image invalid; "
             "`shuffled`: another scene's images; `straight`, `push_*`, `bent_*`: no learned weights):", "",
             "| chunk | colliding | admitted | median progress | collision-free and progressing |",
             "|---|---|---|---|---|"]
    lines += [f"| {n} | {100 * g[n]['collide']:.1f} % | {100 * g[n]['admitted']:.1f} % | {g[n]['progress']:.2f} | "
              f"{100 * g[n].get('clear_progressing', float('nan')):.1f} % |" for n in names]
    lines.append("")
    if "imitation_gap" in g:
        lines += [f"Blind gap (the collision-free successes blinding loses): "
                  f"{100 * g.get('looking_gap', float('nan')):.1f} %; imitation gap (L1 to the expert, not gated): "
                  f"{100 * g['imitation_gap']:.1f} %.", ""]
    for gate in ("A", "B"):
        v = g.get(f"gate_{gate}")
        if v:
            parts = [f"{k} {v[k]['value']:.3g} ({'met' if v[k]['met'] else 'missed'}, target {v[k]['target']:g})"
                     for k in v]
            lines += [f"Gate {gate}: " + "; ".join(parts) + ".", ""]
    return lines


def render(onnx_path: Path, run: Path, measures: list[Path], title: str | None = None, machine: str | None = None,
           export_cmd: str | None = None) -> str:
    meta = _onnx_meta(onnx_path)
    if "armor.config" not in meta:
        raise InputError(f"{onnx_path}: not an ARMOR policy model (no armor.config metadata)")
    cfg, data = json.loads(meta["armor.config"]), json.loads(meta.get("armor.data", "{}"))
    run_cfg = json.loads((run / "config.json").read_text()) if (run / "config.json").is_file() else {}
    options = run_cfg.get("options", {})
    final = data.get("final", {})
    lines = [f"# {title or onnx_path.name}", "",
             "Generated by `armor-train card` from the model file, its training run and `armor-train measure` "
             "(docs/policy.md, \"Model cards\"); edit the run, not this file.", "",
             "## What it is", "", "| | |", "|---|---|",
             f"| model | preset `{cfg['name']}`, layout `{cfg['layout']}`, "
             f"encoder `{cfg.get('sensor_encoder', 'resnet18')}`"
             f", sensor pose {'on' if cfg.get('sensor_pose') else 'off'}, zone points "
             f"{'on' if cfg.get('zone_points') else 'off'}, dim {cfg['dim_model']}, latent {cfg['latent_dim']} |",
             f"| inputs | {cfg['n_sensors']} x {cfg['image_hw'][0]} x {cfg['image_hw'][1]} depth images "
             f"(`armor.sensor` = {meta.get('armor.sensor', 'tof')}), chunk {cfg['chunk']} at "
             f"{meta.get('armor.rate_hz')} Hz |",
             f"| hash | `{meta.get('armor.hash')}` (the runtime refuses it for another robot or constellation) |",
             f"| file | {onnx_path.stat().st_size / 1e6:.1f} MB, weights {meta.get('armor.weights', 'fp32')}, "
             f"digest `{meta.get('armor.digest', 'none')}` |",
             f"| KL | weight {cfg['kl_weight']}, free bits {cfg.get('kl_free_bits', 0)} nats/dim, warm-up "
             f"{cfg.get('kl_warmup_steps', 0)} steps |", ""]
    samples = data.get("samples", {})
    lines += ["## Data", "",
              f"Generator version {data.get('generator_version', '?')}, {samples.get('train', '?')} train / "
              f"{samples.get('val', '?')} validation rows, sensor `{data.get('sensor')}`, train mix "
              f"{json.dumps(data.get('strategy_mix_train', {}))}.", ""]
    lines += ["## Training", "",
              f"{data.get('steps', '?')} steps, {data.get('epochs', '?')} epochs, {final.get('seconds', '?')} s of "
              f"training wall time on {machine or cpu_name()} (torch threads as in the command).", ""]
    if options:
        lines += ["```", train_command(options), "```", ""]
    history = run_history(run)
    if history:
        total = {k: sum(float(h.get(k, 0) or 0) for h in history) for k in ("steps", "rows_seen", "cpu_minutes")}
        lines += [f"History: {len(history)} run(s), {int(total['steps'])} steps, {int(total['rows_seen'])} rows seen, "
                  f"{total['cpu_minutes']:.0f} CPU-minutes in all (each run warm-starts from the one before with "
                  "`--init`; the checkpoint carries the list):", "",
                  "| run | data | generator | steps | rows seen | CPU-minutes | machine | val admitted | val colliding "
                  "| blind gap (collision-free successes) | imitation gap (L1) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for i, h in enumerate(history, 1):
            last = h.get("last") or {}
            lines.append(f"| {i} | `{h.get('data')}` | v{h.get('generator_version')} | {h.get('steps')} | "
                         f"{h.get('rows_seen')} | {h.get('cpu_minutes')} | {h.get('machine')} | "
                         f"{_fmt(str(last.get('val_admitted', '')))} | {_fmt(str(last.get('val_collide', '')))} | "
                         f"{_fmt(str(last.get('looking_gap', '')))} | {_fmt(str(last.get('blind_gap', '')))} |")
        lines.append("")
    rows = curve_rows(run / "log.csv")
    if rows:
        lines += ["Learning curve (`log.csv`; plot `curves.png` beside it; losses in normalised units, blind gap = "
                  "relative L1 increase with every image invalid, diversity = median spread of the 32 candidates' "
                  "final hand positions in cm):", "",
                  "| " + " | ".join(CURVE_COLUMNS) + " |", "|" + "---|" * len(CURVE_COLUMNS)]
        lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in CURVE_COLUMNS) + " |" for r in rows]
        lines.append("")
    for mpath in measures:
        m = json.loads(Path(mpath).read_text())
        lines += [f"## Measured on the {m['split']} split ({m['observations']} observations, "
                  "`armor-train measure`)", "",
                  "| blind L1 / seeing L1 | blind gap | blind shift of the final hand | candidate spread (median) | "
                  "best of N L1 |", "|---|---|---|---|---|",
                  f"| {m['l1_blind']:.4f} / {m['l1']:.4f} | {100 * m['blind_gap']:.1f} % | "
                  f"{m['blind_shift_cm']:.2f} cm "
                  f"| {m['diversity_cm']:.2f} cm (N = {m['candidates']}, scale {m['latent_scale']}) | "
                  f"{m['best_of_n_l1']:.4f} |", ""]
        if "l1_straight" in m:  # measures since the straight line's L1 was added
            lines += [f"The straight line to the goal, on the same observations: L1 {m['l1_straight']:.4f}.", ""]
        if "points_cm" in m:  # measures since the task-space figures were added
            lines += [f"In task space (mean distance of the moving sphere centres to the expert's): "
                      f"{m['points_cm']:.2f} cm seeing, {m['points_cm_blind']:.2f} cm blind "
                      f"(gap {100 * m['blind_gap_points']:.1f} %), {m['points_cm_straight']:.2f} cm for the "
                      "straight line.", ""]
        if "gates" in m:
            lines += gate_lines(m["gates"])
        if "clearance" in m:
            c = m["clearance"]
            lines += [f"Chunks followed in MuJoCo on {c['samples']} avoidance samples: colliding "
                      f"{100 * c['seen_collide']:.0f} % seeing, {100 * c['blind_collide']:.0f} % blind, "
                      f"{100 * c['expert_collide']:.0f} % expert; median smallest obstacle distance "
                      f"{c['seen_min_cm']:.1f} / {c['blind_min_cm']:.1f} / {c['expert_min_cm']:.1f} cm.", ""]
    lines += ["## Closed loop", "",
              "Collision-free successes, holds and the baselines on the v4 test split come from `armor-train eval` "
              "(docs/evaluation.md) and are in docs/results.md.", ""]
    if export_cmd:
        lines += ["## Reproduce", "", "```", train_command(options) if options else "", export_cmd, "```", ""]
    return "\n".join(lines)
