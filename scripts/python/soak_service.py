"""Soak the packaged vibe-edge as systemd would run it, without systemd.

Runs BOX/usr/bin/vibe-edge (the files of the Debian package, unpacked into BOX) with CONFIG under
a fake service manager: NOTIFY_SOCKET is a datagram socket read here, WATCHDOG_USEC the unit's
30 s, WATCHDOG_PID the service's own pid, JOURNAL_STREAM set. Samples RSS and CPU time from
/proc every 10 s; prints a Markdown summary (memory, CPU, the notify messages).

usage: soak_service.py BOX CONFIG SECONDS
"""
import collections
import json
import os
import socket
import subprocess
import sys
import time

box, config, duration = sys.argv[1], sys.argv[2], float(sys.argv[3])
sock_path = os.path.join(box, "notify.sock")
if os.path.exists(sock_path):
    os.remove(sock_path)
sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
sock.bind(sock_path)
sock.settimeout(0.2)
env = {k: v for k, v in os.environ.items() if k not in ("ORT_DYLIB_PATH", "RUST_LOG")}
env.update(NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="30000000", JOURNAL_STREAM="8:1")
exe = os.path.join(box, "usr/bin/vibe-edge")
err = open(os.path.join(box, "stderr.log"), "w")
proc = subprocess.Popen(["sh", "-c", 'WATCHDOG_PID=$$ exec "$0" run --config "$1"', exe, config],
                        env=env, stdout=subprocess.DEVNULL, stderr=err)
tick = os.sysconf("SC_CLK_TCK")
t0 = time.time()
messages, samples, last = [], [], 0.0
while proc.poll() is None and time.time() - t0 < duration:
    try:
        messages.append((time.time() - t0, sock.recv(4096).decode()))
    except socket.timeout:
        pass
    if time.time() - last >= 10:
        last = time.time()
        try:
            rss = next(l for l in open(f"/proc/{proc.pid}/status") if l.startswith("VmRSS")).split()[1]
            stat = open(f"/proc/{proc.pid}/stat").read().rsplit(")", 1)[1].split()
            samples.append((last - t0, int(rss) / 1024, (int(stat[11]) + int(stat[12])) / tick))
        except (OSError, StopIteration):
            pass
if proc.poll() is None:
    proc.terminate()
proc.wait()
while True:
    try:
        messages.append((time.time() - t0, sock.recv(4096).decode()))
    except socket.timeout:
        break
json.dump({"rc": proc.returncode, "samples": samples, "messages": messages}, open(os.path.join(box, "soak.json"), "w"))
lines = [(t, l) for t, m in messages for l in m.split("\n") if l]
kinds = collections.Counter(l.split("=")[0] for _, l in lines)
pings = [t for t, l in lines if l == "WATCHDOG=1"]
gaps = [b - a for a, b in zip(pings, pings[1:])] or [float("nan")]
print(f"exit status {proc.returncode}, {time.time() - t0:.0f} s")
print("| elapsed s | " + " | ".join(f"{t:.0f}" for t, _, _ in samples[1::max(1, len(samples) // 8)]) + " |")
print("|---|" + "---:|" * len(samples[1::max(1, len(samples) // 8)]))
print("| RSS MB | " + " | ".join(f"{r:.1f}" for _, r, _ in samples[1::max(1, len(samples) // 8)]) + " |")
if samples:
    t, _, cpu = samples[-1]
    print(f"CPU: {100 * cpu / t:.0f} % of one core on average")
print(f"notify: {dict(kinds)}; watchdog pings every {min(gaps):.2f}–{max(gaps):.2f} s")
print(open(os.path.join(box, "stderr.log")).read()[-1500:])
