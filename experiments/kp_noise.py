"""Why the fixed-tuned KP-Kalman did better with a frame of latency than without.

A section of ``findings.md`` (:func:`evidence`, :func:`markdown_lines`): a few seeded draws of
the shipped sensing sweep at 2 px of noise, KP-Kalman with the fixed and with the noise-aware
tuning, at latency 0 and 1. Per run, what the estimator was fed
(:func:`bvs_theory.vision.analysis.estimator_diagnostics`): how many frame pairs and updates, the
capture-time span of the pairs, whether each odometry change is the motion between its frames'
capture times (the pairing residual), the innovation against the noise of a frame difference,
and the correlation of a pair's noise with its own motion.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bvs_theory.engine.batch import simulate
from bvs_theory.experiments import SWEEPS
from bvs_theory.sweep.spec import draw_values, load_spec, run_config

__all__ = ["NOISE_PX", "LATENCIES", "TUNINGS", "evidence", "markdown_lines"]

#: The noise of the runs (px, sigma per coordinate), latencies (frames) and tunings compared.
NOISE_PX = 2.0
LATENCIES = (0, 1)
TUNINGS = ("fixed", "noise-aware")
_FEATURES = ("u1", "u2", "v1", "th1", "th2")


def _draws(spec: Any, latency: int) -> list[int]:
    """Draw ids of the sensing sweep at :data:`NOISE_PX` and ``latency``, noise-aware cell (any sample)."""
    for cell in range(spec.n_cells):
        values, _ = draw_values(spec, cell * spec.samples)
        if (values["sensing.pixel_noise_px"], values["sensing.latency_frames"],
                values.get("controller.kp_tuning")) == (NOISE_PX, latency, "noise-aware"):
            return [cell * spec.samples + sample for sample in range(spec.samples)]
    raise ValueError(f"the sensing sweep has no cell at {NOISE_PX} px and latency {latency}")


def evidence(draws: int = 3) -> dict[str, Any]:
    """The runs' outcomes and estimator diagnostics, grouped by (latency, tuning).

    Returns ``{"noise_px", "draws", "groups": [{latency, tuning, converged, runs, pairs, updates,
    span_s, pairing_residual, innovation_rms, noise_rms, noise_odometry_correlation, ...}]}`` with
    the per-run diagnostics averaged over the draws (plain floats and lists).
    """
    spec = load_spec(SWEEPS / "sensing.toml")
    method = spec.methods.index("kp-kalman")
    groups = []
    for latency in LATENCIES:
        ids = _draws(spec, latency)[:draws]
        for tuning in TUNINGS:
            diags, statuses = [], []
            for draw in ids:
                config = run_config(spec, (draw * len(spec.methods) + method) * len(spec.levels))
                result = simulate(config.with_controller(kp_tuning=tuning))
                statuses.append(result.status)
                diags.append(result.metadata["estimator"])
            mean = {key: np.nanmean([d[key] for d in diags], axis=0).tolist()
                    for key in ("pairs", "updates", "pairing_residual", "innovation_rms", "noise_rms",
                                "noise_odometry_correlation", "noise_odometry_correlation_used")}
            groups.append({"latency": latency, "tuning": tuning, "runs": len(ids),
                           "converged": statuses.count("converged"), "statuses": statuses,
                           "span_s": [min(d["span_s"][0] for d in diags), max(d["span_s"][1] for d in diags)],
                           "assumed_noise_rms": diags[0]["assumed_noise_rms"], **mean})
    return {"noise_px": NOISE_PX, "draws": draws, "groups": groups}


def markdown_lines(ev: dict[str, Any], kalman_r: float) -> list[str]:
    """The findings section of :func:`evidence`; ``kalman_r`` the fixed filter's r (px^2, deg^2)."""
    vec = lambda v: "(" + ", ".join(f"{x:.2f}" for x in v) + ")"  # noqa: E731
    lines = ["## 6. KP-Kalman under noise: why latency 0 did worse than latency 1", "",
             f"{ev['draws']} draws of the sensing sweep at {ev['noise_px']:g} px (sigma per pixel coordinate), "
             "KP-Kalman with the fixed tuning (the noise-free constants) and the noise-aware one, at latency 0 and "
             "1 frame (30 Hz). Per group, the mean over its runs of what the estimator was fed "
             f"(features in the order {', '.join(_FEATURES)}; px and deg):", "",
             "| latency | tuning | converged | pairs | updates | pair span (s) | pairing residual | "
             "innovation rms | noise rms of a pair | assumed | corr(noise, motion) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in ev["groups"]:
        assumed = (vec(np.sqrt(np.broadcast_to(kalman_r, 5))) + " (r)" if g["tuning"] == "fixed"
                   else vec(g["assumed_noise_rms"]))
        lines.append(f"| {g['latency']} | {g['tuning']} | {g['converged']} / {g['runs']} | {g['pairs']:.0f} | "
                     f"{g['updates']:.0f} | {g['span_s'][0]:.3f}-{g['span_s'][1]:.3f} | "
                     f"{g['pairing_residual']:.1e} | {vec(g['innovation_rms'])} | {vec(g['noise_rms'])} | {assumed} | "
                     f"{g['noise_odometry_correlation']:.2f} |")
    lines += ["", "What it says. The pairing is right: every odometry change is the motion between its two "
              "frames' capture times (the true feature change equals the true Jacobian times it to second order: "
              "a residual of order one would mean a pair off by a tick), and with the fixed tuning every pair "
              "spans exactly one frame at both latencies (one update per tick at most, no frame reused). The "
              "innovation is the noise of a frame difference (2 sigma^2 per pixel feature), about "
              f"{np.sqrt(2) * ev['noise_px']:.1f} px, while the fixed filter assumes sqrt(r) = "
              f"{np.sqrt(kalman_r):.2f} px: it trusts every noisy pair about "
              f"{2 * ev['noise_px'] ** 2 / kalman_r:.0f} times too much and its estimate wanders. Latency 0 is "
              "worse because there the noise of the older frame of a pair is in the pair's feature change and, "
              "through the command it drove, in the pair's motion: the noise is correlated with the motion "
              "(the last column; near 0 at latency 1, where the command between two frames came from an older "
              "frame), which biases the estimate (closed-loop identification). The noise-aware law assumes the "
              "noise (r = kalman_r + the frame-difference variance) and spans each pair until the motion "
              "predicts a change of 3 noise deviations, which removes both effects.", ""]
    return lines
