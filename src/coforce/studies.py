"""Studies that compare schemes over a parameter, written as one folder with a table and a figure.

``speed_study``: the rigid-grasp paper's conclusion (tighter force regulation and higher motion
speed than leader/follower) measured rather than assumed — decentralized squeeze control
(B14 + B20) against the leader/follower baseline on the same rest-to-rest task at several
motion speeds: force regulation error (max ‖f − f_des‖) and motion accuracy side by side. The
baseline is run twice: with the shipped, compliant followers (admittance spring K_a = 200 N/m),
and *best-tuned* — at each speed the follower gains of ``FOLLOWER_GRID`` with the smallest force
deviation — so the comparison does not rest on one tuning. "Achievable speed" (chosen
definition): the shortest move time whose force deviation stays below ``force_band_N`` (default
25 % of the squeeze magnitude, 5.5 N) with the load within 2 cm of its goal. The study reports;
it is not a pass/fail claim.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from coforce.kinds.pipeline import load_and_build
from coforce.kinds.rigid_grasp.figures import plot_speed_study
from coforce.kinds.rigid_grasp.metrics import grasp_metrics
from coforce.results.run_folder import RunFolder
from coforce.scenarios.library import library_path
from coforce.sim.grasp_simulate import simulate_grasp

__all__ = ["speed_study", "MOVE_TIMES_S"]

#: move times of the 0.32 m trapezoid, slow to fast (chosen)
MOVE_TIMES_S = (4.0, 3.0, 2.0, 1.5, 1.0, 0.75, 0.5)
SCHEMES = {
    "decentralized": "rigid-grasp-trapezoid",
    "leader-follower": "rigid-grasp-leader-follower",
}
#: follower admittance gains (K_a [N/m], D_a [N·s/m]) tried for the best-tuned baseline (chosen)
FOLLOWER_GRID = ((200.0, 60.0), (1000.0, 130.0), (3000.0, 230.0), (10000.0, 300.0))


def _one(scenario: str, move_time_s: float, extra: list[str] | None = None) -> dict:
    over = [
        f"task.move_time_s={move_time_s!r}",
        f"task.accel_time_s={move_time_s / 4!r}",
        f"scenario.duration_s={0.5 + move_time_s + 3.0!r}",
    ] + list(extra or [])
    setup, _ = load_and_build(str(library_path(scenario)), over)
    sc = setup.scenario
    res = simulate_grasp(
        setup.plant,
        setup.controller,
        plan=setup.plan,
        duration_s=sc.scenario.duration_s,
        f_des=setup.f_des,
        clock_offsets_s=setup.offsets,
        sensor=setup.sensor,
        divergence_m=sc.sim.divergence_m,
    )
    m = grasp_metrics(
        res.trajectory,
        grasp=setup.grasp,
        Kp=setup.Kp,
        kI=setup.kI,
        damping_N_s_m=sc.load.damping_N_s_m,
        wall_time_s=res.wall_time_s,
        integral_law=False,
    )
    return {
        "move_time_s": move_time_s,
        "status": res.status,
        **{
            k: m[k]
            for k in (
                "max_force_deviation_N",
                "final_load_position_error_m",
                "rms_tracking_error_m",
                "max_contact_angle_deg",
                "final_squeeze_error_N",
            )
        },
    }


def speed_study(out_dir: Path, *, move_times_s=MOVE_TIMES_S, force_band_N: float = 5.5) -> dict:
    rows = []
    for scheme, scenario in SCHEMES.items():
        for mt in move_times_s:
            rows.append({"scheme": scheme, **_one(scenario, mt)})
    for mt in move_times_s:  # the best-tuned baseline at each speed
        tries = [
            (
                ka,
                da,
                _one(
                    SCHEMES["leader-follower"],
                    mt,
                    [f"gains.follower_K_a_N_m={ka!r}", f"gains.follower_D_a_N_s_m={da!r}"],
                ),
            )
            for ka, da in FOLLOWER_GRID
        ]
        ok = [
            t
            for t in tries
            if t[2]["status"] == "complete" and t[2]["max_force_deviation_N"] is not None
        ]
        ka, da, best = min(ok, key=lambda t: t[2]["max_force_deviation_N"])
        rows.append(
            {
                "scheme": "leader-follower (best-tuned)",
                **best,
                "follower_K_a_N_m": ka,
                "follower_D_a_N_s_m": da,
            }
        )
    schemes = ("decentralized", "leader-follower", "leader-follower (best-tuned)")
    achievable = {}
    for scheme in schemes:
        ok = [
            r["move_time_s"]
            for r in rows
            if r["scheme"] == scheme
            and r["status"] == "complete"
            and r["max_force_deviation_N"] is not None
            and r["max_force_deviation_N"] < force_band_N
            and r["final_load_position_error_m"] is not None
            and r["final_load_position_error_m"] < 0.02
        ]
        achievable[scheme] = min(ok) if ok else None
    by_t = {}
    for r in rows:
        by_t.setdefault(r["move_time_s"], {})[r["scheme"]] = r["max_force_deviation_N"]
    summary = {"force_band_N": force_band_N, "achievable_move_time_s": achievable}
    for other in ("leader-follower", "leader-follower (best-tuned)"):
        ratio = [
            v["decentralized"] / v[other]
            for v in by_t.values()
            if v.get(other) and v.get("decentralized") is not None
        ]
        summary[f"force_deviation_ratio_decentralized_over_{other}"] = {
            "min": float(np.min(ratio)),
            "max": float(np.max(ratio)),
        }
    folder = RunFolder.create(
        Path(out_dir),
        "rigid-grasp-speed-study",
        scenario_raw={
            "study": {
                "move_times_s": list(move_times_s),
                "schemes": dict(SCHEMES),
                "force_band_N": force_band_N,
            }
        },
        seed=0,
    )
    folder.write_json("study.json", {"rows": rows, "summary": summary})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
    w.writeheader()
    w.writerows(rows)
    folder.write_text("study.csv", buf.getvalue())
    with folder.figures() as figdir:
        plot_speed_study(rows, figdir / "speed_study.png")
    folder.finish(status="complete", diagnosis=None, wall_time_s=0.0)
    return {"rows": rows, "summary": summary, "folder": folder.path}
