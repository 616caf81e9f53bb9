"""Real-time factor of the paper's wall scenario on the MuJoCo quadrotor.

Run with ``make bench``. One closed loop (L2 k=1 E_max=0.05, the whole 25 s scenario:
operator and device at 1 kHz, physics at 1 kHz, generator at 20 Hz) on the double
integrator and on the MuJoCo quadrotor without rendering and with the first-person
camera rendered at 15 and 30 Hz, all in this one process. Writes
``benchmarks/results/mujoco.json`` and ``.md``.
"""

from __future__ import annotations

import time

import numpy as np

from reporting import arguments, markdown, write
from safeteleop.config.scenario import load_scenario


def fly(scenario, plant, camera_hz=None):
    law = scenario.condition(scenario.shadow_render).law
    on_servo = None
    frames = [0]
    if camera_hz:
        every = round(scenario.device.servo_rate_hz / camera_hz)
        ticks = [0]

        def on_servo(t, d, force, contact):
            if ticks[0] % every == 0:
                plant.render("fpv")
                frames[0] += 1
            ticks[0] += 1

    start = time.perf_counter()
    scenario.simulate(law, plant, on_servo=on_servo)
    elapsed = time.perf_counter() - start
    return {"wall_s": elapsed, "real_time_factor": scenario.duration / elapsed, "frames": frames[0]}


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario()
    fly(scenario.shortened(1.0), scenario.plant("mujoco"))  # JIT warm-up
    cases = {
        "double integrator": lambda: fly(scenario, scenario.plant("point")),
        "MuJoCo, no rendering": lambda: fly(scenario, scenario.plant("mujoco")),
        "MuJoCo, FPV camera 15 Hz (320×240)": lambda: fly(scenario, scenario.plant("mujoco"), 15),
        "MuJoCo, FPV camera 30 Hz (320×240)": lambda: fly(scenario, scenario.plant("mujoco"), 30),
    }
    results = {}
    for name, case in cases.items():
        runs = [case() for _ in range(args.repeats if "camera" not in name else 1)]
        best = max(runs, key=lambda r: r["real_time_factor"])
        results[name] = {
            **best,
            "median_real_time_factor": float(np.median([r["real_time_factor"] for r in runs])),
        }
    baseline = results["double integrator"]["real_time_factor"]
    write(
        args.out,
        "mujoco",
        results,
        markdown(
            f"Paper wall scenario, {scenario.duration:g} s simulated, one closed loop:",
            ("plant", "wall time (s)", "real-time factor", "vs double integrator"),
            (
                f"| {name} | {row['wall_s']:.2f} | {row['real_time_factor']:.1f}× | "
                f"{row['real_time_factor'] / baseline:.2f} |"
                for name, row in results.items()
            ),
        ),
    )


if __name__ == "__main__":
    main()
