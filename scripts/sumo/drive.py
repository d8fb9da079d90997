#!/usr/bin/env python3
"""Drive the vehicles of a recorded window inside Eclipse SUMO with an exported vibe policy.

    drive.py --policy policy.onnx --scene scene.geojson --window W.csv --out sumo.csv [--net-dir D]

1. The SUMO network is made from the scene's route prototypes (the policy's sidecar: the centre
   lines the data drove, one edge each, in the scene's own coordinates: netconvert from plain XML
   with the offset normalisation off), so SUMO's map and vibe's are the same frame.
2. Every vehicle of the window enters SUMO at its recorded first state, as `vibe-policy rollout`
   and `vibe-train rollout` let it enter (`vibe_policy.Window` is the same bookkeeping in Rust);
   pedestrians and other road users are replayed from the recording.
3. At every SUMO step each driven vehicle's action comes from the runtime (`vibe_policy.Runtime`)
   and SUMO moves it there with TraCI's `moveToXY` (keepRoute=2: anywhere, at exactly that
   position and heading; SUMO's position is the front bumper, vibe's the box centre).
4. What SUMO reports back (`getPosition`, `getAngle`) is written as the rollout CSV, in
   `vibe-train rollout`'s columns, so `vibe-train rollout --from sumo.csv` scores it and
   `--check` compares it with another rollout row by row.

With --sumo-authority the runtime takes SUMO's reported states back before every step
(`Runtime.place`), for a simulator that may move vehicles itself.
"""
import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import xml.sax.saxutils as xml

import sumo  # eclipse-sumo's wheel: SUMO_HOME and the binaries
import traci
import vibe_policy

COLUMNS = ["track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy", "psi_rad", "length", "width",
           "controlled", "window_start", "policy"]


def sumo_bin(name):
    return os.path.join(sumo.SUMO_HOME, "bin", name)


def build_network(sidecar, out_dir):
    """The route prototypes as one SUMO edge each (nodes at their ends), in the scene's frame."""
    routes = (sidecar.get("routes") or {}).get("routes") or []
    nodes, edges = [], []
    for i, r in enumerate(routes):
        pts = r["points"]
        if len(pts) < 2:
            continue
        (ax, ay), (bx, by) = pts[0], pts[-1]
        nodes.append('<node id="n%da" x="%r" y="%r"/>' % (i, ax, ay))
        nodes.append('<node id="n%db" x="%r" y="%r"/>' % (i, bx, by))
        shape = " ".join("%r,%r" % (x, y) for x, y in pts)
        edges.append('<edge id="r%d" from="n%da" to="n%db" numLanes="1" speed="20" shape=%s/>'
                     % (i, i, i, xml.quoteattr(shape)))
    if not edges:  # a policy without route waypoints: one edge across the scene is enough
        nodes += ['<node id="na" x="-100" y="0"/>', '<node id="nb" x="100" y="0"/>']
        edges.append('<edge id="r0" from="na" to="nb" numLanes="1" speed="20"/>')
    nod, edg, net = (os.path.join(out_dir, f) for f in ("vibe.nod.xml", "vibe.edg.xml", "vibe.net.xml"))
    with open(nod, "w") as f:
        f.write("<nodes>\n%s\n</nodes>\n" % "\n".join(nodes))
    with open(edg, "w") as f:
        f.write("<edges>\n%s\n</edges>\n" % "\n".join(edges))
    done = subprocess.run([sumo_bin("netconvert"), "--node-files", nod, "--edge-files", edg, "-o", net,
                           "--offset.disable-normalization", "true", "--no-turnarounds", "true",
                           "--no-warnings", "true"], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit("netconvert failed: %s" % done.stderr.strip()[-500:])
    return net, edges[0].split('"')[1]


def front(x, y, psi, length):
    return x + 0.5 * length * math.cos(psi), y + 0.5 * length * math.sin(psi)


def sumo_angle(psi):
    """vibe's heading (rad, counter-clockwise from +x) as SUMO's (degrees, clockwise from north)."""
    return (90.0 - math.degrees(psi)) % 360.0


def vibe_psi(angle):
    return math.atan2(math.cos(math.radians(angle)), math.sin(math.radians(angle)))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True, help="the exported policy.onnx (its policy.json beside it)")
    ap.add_argument("--scene", required=True, help="the scene GeoJSON the policy was trained on")
    ap.add_argument("--window", required=True, help="the recorded window (trajectory CSV)")
    ap.add_argument("--out", required=True, help="where to write what SUMO recorded (rollout CSV)")
    ap.add_argument("--net-dir", help="keep the generated SUMO network here (default: a temporary folder)")
    ap.add_argument("--sumo-authority", action="store_true",
                    help="feed SUMO's reported states back into the runtime before every step")
    ap.add_argument("--check", help="a rollout CSV of the same window to compare with, row by row (e.g. vibe-policy rollout's)")
    ap.add_argument("--tolerance", type=float, default=1e-4, help="--check: the largest allowed position difference, m")
    a = ap.parse_args()
    os.environ.setdefault("SUMO_HOME", sumo.SUMO_HOME)

    rt = vibe_policy.Runtime(a.policy, a.scene)
    with open(os.path.splitext(a.policy)[0] + ".json") as f:
        sidecar = json.load(f)
    label = "sumo:%s" % sidecar.get("training", {}).get("algorithm", "policy")
    win = vibe_policy.Window(a.window, rt)
    tmp = tempfile.TemporaryDirectory()
    net_dir = a.net_dir or tmp.name
    os.makedirs(net_dir, exist_ok=True)
    net, first_edge = build_network(sidecar, net_dir)
    traci.start([sumo_bin("sumo"), "-n", net, "--step-length", repr(rt.dt), "--no-step-log", "true",
                 "--no-warnings", "true", "--collision.action", "none", "--time-to-teleport", "-1"])
    traci.route.add("vibe", [first_edge])
    first, last = win.frames
    lengths, in_sumo, rows = {}, set(), []
    worst_echo = 0.0
    while True:
        fr = win.frame(rt)
        if fr is None:
            break
        for vid in fr["ended"]:
            rt.remove(vid)
            if vid in in_sumo:
                traci.vehicle.remove(str(vid))
                in_sumo.discard(vid)
        # what SUMO has now: the driven vehicles where their last move put them
        reported = {}
        for vid in in_sumo:
            fx, fy = traci.vehicle.getPosition(str(vid))
            psi = vibe_psi(traci.vehicle.getAngle(str(vid)))
            L = lengths[vid]
            reported[vid] = (fx - 0.5 * L * math.cos(psi), fy - 0.5 * L * math.sin(psi), psi)
        for r in fr["rows"]:
            out = dict(r)
            if r["controlled"] and r["track_id"] in reported:
                x, y, psi = reported[r["track_id"]]
                worst_echo = max(worst_echo, math.hypot(x - r["x"], y - r["y"]))
                out.update(x=x, y=y, psi_rad=psi)
            out["controlled"] = int(bool(r["controlled"]))
            out["window_start"] = first
            out["policy"] = label
            rows.append(out)
        for e in fr["entering"]:
            vid = e["id"]
            traci.vehicle.add(str(vid), "vibe", typeID="DEFAULT_VEHTYPE")
            traci.vehicle.setLength(str(vid), e["length"])
            traci.vehicle.setWidth(str(vid), e["width"])
            lengths[vid] = e["length"]
            fx, fy = front(e["x"], e["y"], e["psi"], e["length"])
            traci.vehicle.moveToXY(str(vid), "", -1, fx, fy, angle=sumo_angle(e["psi"]), keepRoute=2)
            in_sumo.add(vid)
        if fr["frame"] == last:
            break
        if a.sumo_authority:
            for r in fr["rows"]:
                vid = r["track_id"]
                if r["controlled"] and vid in reported:
                    x, y, psi = reported[vid]
                    if (x, y) != (r["x"], r["y"]):
                        rt.place(vid, x, y, r["vx"], r["vy"], psi)
                        win.moved(vid, x, y, r["vx"], r["vy"], psi)
        arrived = []
        for s in rt.step(others=fr["others"], entering=fr["entering"]):
            vid = s["id"]
            win.moved(vid, s["x"], s["y"], s["vx"], s["vy"], s["psi"])
            fx, fy = front(s["x"], s["y"], s["psi"], lengths[vid])
            traci.vehicle.moveToXY(str(vid), "", -1, fx, fy, angle=sumo_angle(s["psi"]), keepRoute=2)
            if s["at_goal"]:
                arrived.append(vid)
        for vid in arrived:
            rt.remove(vid)
            win.arrived(vid)
            traci.vehicle.remove(str(vid))
            in_sumo.discard(vid)
        traci.simulationStep()
    traci.close()
    with open(a.out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    driven = sum(r["controlled"] for r in rows)
    print("%s: %d frames from %d in SUMO, %d vehicles driven (%d driven rows); SUMO's reported positions "
          "differ from the runtime's by at most %.1e m; wrote %s"
          % (a.window, last - first + 1, first, win.driven, driven, worst_echo, a.out))
    if a.check:
        with open(a.check) as f:
            theirs = {(int(r["track_id"]), int(r["frame_id"])): r for r in csv.DictReader(f)}
        ours = {(r["track_id"], r["frame_id"]): r for r in rows}
        missing = set(theirs) ^ set(ours)
        worst, at = 0.0, None
        for k in set(theirs) & set(ours):
            d = max(abs(float(theirs[k]["x"]) - ours[k]["x"]), abs(float(theirs[k]["y"]) - ours[k]["y"]))
            if str(int(bool(ours[k]["controlled"]))) != theirs[k]["controlled"]:
                sys.exit("check: track %d frame %d: controlled differs" % k)
            if d > worst:
                worst, at = d, k
        where = (" at track %d frame %d" % at) if at else ""
        print("check against %s: %d and %d rows, %d in one only; largest position difference %.1e m%s"
              % (a.check, len(ours), len(theirs), len(missing), worst, where))
        if missing or worst > a.tolerance:
            sys.exit("check failed: %d rows in one rollout only, largest difference %.1e m (tolerance %.0e m)"
                     % (len(missing), worst, a.tolerance))


if __name__ == "__main__":
    try:
        main()
    except (OSError, ValueError, RuntimeError, traci.exceptions.TraCIException) as e:
        # one line naming the file or road user, not a traceback
        sys.exit("drive.py: error: %s" % e)
