"""Writes the example parameter files (run from the repository root: python examples/generate_params.py).

Each file is a plausible scene for its program; the numbers are seeded so the
files are reproducible. Lengths 10 and 300, as in the paper's experiments.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

HERE = Path(__file__).resolve().parent


def obstacle(T: int) -> dict[str, object]:
    # a path curving past an obstacle the classifier is unsure about
    x = [[round(1.0 + 0.05 * i, 6), round(0.8 * math.sin(i / max(T, 10) * 3.0) - 0.2, 6)] for i in range(T)]
    return {"x": x, "Mu": [1.0, 0.6], "Sigma": [[0.04, 0.01], [0.01, 0.09]]}


def battery(T: int) -> dict[str, object]:
    height = [round(12.0 if (i // 7) % 3 == 1 else 6.0, 3) for i in range(T)]
    level = [round(4.0 - 1.5 * i / T, 6) for i in range(T)]
    return {"height": height, "logbatteryLevel": level, "variance": 0.02 / max(1, T // 10),
            "heightThresh": 10.0, "batteryThresh": 2.0}


def car(T: int) -> dict[str, object]:
    t = [round(0.1 * i, 6) for i in range(T)]
    x = [round(3.0 * ti, 6) for ti in t]
    y = [round(0.0 + 0.3 * math.sin(ti), 6) for ti in t]
    return {"x": x, "y": y, "t": t, "mu_x": 6.0, "mu_y": 3.2, "mu_sx": 2.5, "mu_sy": 0.0,
            "sigma_sq": 0.05, "Thresh": 1.5}


def main() -> None:
    files = {
        "avoid_obstacle.params.json": obstacle(10),
        "avoid_obstacle_any.params.json": obstacle(10),
        "avoid_obstacle_any.T300.json": obstacle(300),
        "battery_aware_flight.params.json": battery(10),
        "battery_aware_flight.T300.json": battery(300),
        "avoid_car_crash.params.json": car(10),
        "avoid_car_crash.T300.json": car(300),
        "reach_goal.params.json": {"vx": [1.0] * 12, "dt": 0.5, "goal": 5.0, "Radius": 0.75,
                                   "corridor": 8.0, "wind_mean": 0.0, "wind_var": 0.04},
        "braking_dynamics.params.json": {"brake_cmd": [0.0, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
                                                       1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
                                         "v0": 10.0, "dt": 0.1, "obstacle": 15.0, "decel_mean": 8.0,
                                         "decel_var": 1.0, "margin": 1.0},
        "lane_keeping.params.json": {"lateral": [round(0.3 * math.sin(i / 4), 6) for i in range(20)],
                                     "halfWidth": 1.5, "bias_var": 0.1, "drift_var": 0.001},
        "sensor_failure.params.json": {"beamRange": [12.0, 30.0, 28.0, 8.0], "failureProb": [0.1, 0.2, 0.05, 0.5],
                                       "obstacleRange": 20.0, "brake_shape": 9.0, "brake_rate": 0.75},
    }
    for name, obj in files.items():
        (HERE / name).write_text(json.dumps(obj) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
