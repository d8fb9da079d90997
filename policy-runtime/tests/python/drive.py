"""Drives the scenario of policy-runtime/tests/c_abi.rs through the Python module and prints
every step's bits, as tests/c/drive.c does. Usage: python drive.py POLICY.onnx SCENE.geojson"""
import math
import struct
import sys

import vibe_policy


def bits(v):
    return "%016x" % struct.unpack("<Q", struct.pack("<d", v))[0]


def car(i, x, y, psi, goal_exit):
    return {"id": i, "class": "car", "length": 4.5, "width": 1.8, "x": x, "y": y,
            "vx": 6.0 * math.cos(psi), "vy": 6.0 * math.sin(psi), "psi": psi, "goal_exit": goal_exit}


def main(policy, scene):
    try:
        vibe_policy.Runtime("/nonexistent/policy.onnx", scene)
        raise SystemExit("loaded a missing policy")
    except FileNotFoundError as e:
        print("error: %s" % e)
    rt = vibe_policy.Runtime(policy, scene)
    print("dt %s" % bits(rt.dt))
    for step in range(60):
        t = step * rt.dt
        walker = {"id": 100, "class": "pedestrian", "length": 0.5, "width": 0.5,
                  "x": -5.0 + 1.2 * t, "y": -12.0, "vx": 1.2, "vy": 0.0, "psi": 0.0}
        entering = []
        if step == 0:
            entering = [car(1, -40.0, -2.0, 0.0, 2), car(2, -2.0, -40.0, math.pi / 2, 3), car(3, 40.0, 2.0, math.pi, 4)]
        if step == 10:
            entering = [car(4, 2.0, 40.0, -math.pi / 2, 1)]
        if step == 30 and not rt.remove(1):
            raise SystemExit("remove failed")
        if step == 20:
            try:
                rt.step([walker, walker])
                raise SystemExit("a duplicate id was accepted")
            except ValueError as e:
                print("refused: %s" % e)
        for s in rt.step(others=[walker], entering=entering):
            flags = "".join("1" if s[k] else "0" for k in ("entered", "collided", "offroad", "at_goal"))
            print("%d %d %s %s" % (step, s["id"], flags,
                                   " ".join(bits(s[k]) for k in ("forward", "left", "x", "y", "vx", "vy", "psi"))))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
