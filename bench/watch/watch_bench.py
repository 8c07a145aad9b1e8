#!/usr/bin/env python3
"""lensqc watch bench: latency from file to verdict on a warm station (figures only, never a
timed assertion).

    watch_bench.py LENSQC WORKDIR [ONE_BY_ONE] [BURST]

A progressive design (make-sample defaults: 70 mm blank, 1 mm raster over 60 mm, about 2 800
points, 1 mm probe) and 5 measurements of it (seeds 1..5) are made once in WORKDIR/gen. A watch
is started on WORKDIR/in; once its design is prepared and its first lens checked (warm-up, not
counted), ONE_BY_ONE files (default 10) are dropped one at a time, each after the verdict of the
one before (alternately written and closed in place and renamed in), then BURST files (default
50) are renamed in at once. Latency of a file = the time its verdict line appears on the watch's
stdout minus the time its writer closed or renamed it; for the burst it includes the wait behind
the files before it. Printed: median and max for each, and the station's own split (check,
outputs, history row) as medians.
"""
import json
import os
import shutil
import statistics
import subprocess
import sys
import threading
import time

lensqc, work = sys.argv[1], sys.argv[2]
one_by_one = int(sys.argv[3]) if len(sys.argv) > 3 else 10
burst = int(sys.argv[4]) if len(sys.argv) > 4 else 50
gen, inbox, stage, out = (os.path.join(work, d) for d in ("gen", "in", "stage", "out"))

if not os.path.exists(os.path.join(gen, "ready")):
    shutil.rmtree(gen, ignore_errors=True)
    for seed in range(1, 6):
        subprocess.run([lensqc, "make-sample", "--kind", "progressive", "--seed", str(seed),
                        "--out", os.path.join(gen, f"s{seed}"), "--no-iges", "--quiet"], check=True)
    shutil.copy(os.path.join(gen, "s1", "design.step"), os.path.join(gen, "pal.step"))
    open(os.path.join(gen, "ready"), "w").close()
for d in (inbox, stage, out):
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
points = sum(1 for line in open(os.path.join(gen, "s1", "measured.xyz")) if line[:1] not in "#\n")

watch = subprocess.Popen([lensqc, "watch", inbox, "--design", os.path.join(gen, "pal.step"),
                          "--out", out, "--probe-radius", "1", "--index", "1.53", "--settle-s", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
seen = {}  # lens id -> (time the line was read, fields)
cond = threading.Condition()


def reader():
    for line in watch.stdout:
        t = time.time()
        parts = line.split()
        fields = dict(p.split("=", 1) for p in parts[2:] if "=" in p)
        with cond:
            seen[parts[0]] = (t, parts[1], fields)
            cond.notify_all()


threading.Thread(target=reader, daemon=True).start()


def wait_for(ids, timeout=600):
    with cond:
        if not cond.wait_for(lambda: all(i in seen for i in ids), timeout):
            sys.exit(f"timed out waiting for {len(ids)} verdicts ({sum(i in seen for i in ids)} seen)")


def drop(name, seed, rename):
    src = os.path.join(gen, f"s{seed}", "measured.xyz")
    if rename:
        shutil.copy(src, os.path.join(stage, name))
        os.rename(os.path.join(stage, name), os.path.join(inbox, name))
    else:
        shutil.copy(src, os.path.join(inbox, name))  # written and closed in place
    return time.time()


def cpu_seconds():
    # utime + stime of the watch process (all its threads), in clock ticks.
    fields = open(f"/proc/{watch.pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def report(label, ids, dropped):
    lat = [seen[i][0] - dropped[i] for i in ids]
    own = [float(seen[i][2]["latency_s"]) for i in ids]
    split = {k: statistics.median(float(seen[i][2][k]) for i in ids) for k in ("check_s", "outputs_s", "record_s")}
    verdicts = sorted({seen[i][1] for i in ids})
    stages = {}
    for i in ids:
        for k, v in json.load(open(os.path.join(out, "lenses", i, "result.json")))["timing_seconds"].items():
            stages.setdefault(k, []).append(v)
    p90 = sorted(lat)[min(len(lat) - 1, int(0.9 * len(lat)))]
    print(f"{label}: {len(ids)} lenses, file to verdict median {statistics.median(lat):.3f} s, "
          f"90th percentile {p90:.3f} s, max {max(lat):.3f} s "
          f"(station's own figure: median {statistics.median(own):.3f} s, "
          f"max {max(own):.3f} s); per lens median check {split['check_s']:.3f} s, outputs "
          f"{split['outputs_s']:.3f} s, history row {split['record_s']:.3f} s; verdicts {verdicts}")
    print("  the check's stages, median s: " + ", ".join(
        f"{k} {statistics.median(v):.3f}" for k, v in sorted(stages.items(), key=lambda kv: -statistics.median(kv[1]))))


t0 = time.time()
drop("warmup.xyz", 1, True)
wait_for(["warmup"])
print(f"== lensqc watch bench: {points}-point progressive lens, {os.cpu_count()} cores, load "
      f"average {open('/proc/loadavg').read().split()[0]}; start and warm-up lens {time.time() - t0:.2f} s")
dropped = {}
ids = []
cpu0 = cpu_seconds()
for i in range(one_by_one):
    lens = f"one-{i:03d}"
    dropped[lens] = drop(lens + ".xyz", 1 + i % 5, rename=i % 2 == 1)
    wait_for([lens])
    ids.append(lens)
report("one by one", ids, dropped)
print(f"one by one: the station's processor time {(cpu_seconds() - cpu0) / one_by_one:.3f} s per lens "
      "(all its threads; what the wall time would be on an idle single core)")
time.sleep(0.5)
for i in range(burst):
    shutil.copy(os.path.join(gen, f"s{1 + i % 5}", "measured.xyz"), os.path.join(stage, f"burst-{i:03d}.xyz"))
bids = []
cpu0 = cpu_seconds()
for i in range(burst):
    lens = f"burst-{i:03d}"
    os.rename(os.path.join(stage, lens + ".xyz"), os.path.join(inbox, lens + ".xyz"))
    dropped[lens] = time.time()
    bids.append(lens)
wait_for(bids)
cpu_burst = (cpu_seconds() - cpu0) / burst
report(f"burst of {burst}", bids, dropped)
span = max(seen[i][0] for i in bids) - min(dropped[i] for i in bids)
print(f"burst: all {burst} verdicts {span:.2f} s after the first file, {60 * burst / span:.1f} lenses/min")
watch.terminate()
print(f"burst: the station's processor time {cpu_burst:.3f} s per lens")
print(f"watch exit code after SIGTERM: {watch.wait(60)}")
