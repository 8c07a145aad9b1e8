#!/usr/bin/python3
"""Issue 31's targets in one table: target | lensqc's figure | peer's figure | met?

    /usr/bin/python3 bench/qc/targets.py [--runs 5] [--with-10m] [--no-1m] [--write-docs]
                                         [--lensqc build/src/cli/lensqc]

(bench/qc/targets.sh runs it the same way.) Figures only: nothing fails on a number and no test
is timed. Rows, on whatever machine it runs on (the targets are for this project's 2-core one):
  - `lensqc check` of a generated ~1 M-point PAL (make-sample --kind progressive --step-mm 0.0531,
    kept in $LENSQC_BENCH_DATA, default /tmp/lensqc-memory-bench, with memory_bench.sh's):
    process wall time (start to exit: verdict and every output written) with
    --deviations-format auto (the binary PLY above 200 000 points), warm tessellation cache, best
    and median of --runs, <= 3 s; peak RSS (/usr/bin/time %M) <= 500 MB; beside them the
    deviation's RMS and PV against truth.json's true deviation without the planted outliers.
  - with --with-10m, one run of ~10 M points (step 0.0168 mm) under lensqc's --max-memory-mb
    (--max-memory-mb-10m, default 6000) and `ulimit -v` (--ulimit-v-mb, default 12000), <= 30 s
    and <= 4 GB: what happens is reported (a refusal by the memory limit, a kill, or the figures).
  - samples/pal (2 821 points): cold (a fresh --cache-dir each run) <= 0.25 s and warm <= 0.15 s,
    best and median of --runs, with the registration's residual RMS beside the truth's.
  - its registration (sum of result.json registration.stages[*].seconds) <= half of Open3D's
    point-to-plane ICP (icp_peer.py: the peer as issue 31 defines it) at equal or better
    accuracy, interleaved with the warm checks; samples/pal-40k the same: check <= 0.6 s,
    registration no slower than ICP.
"met" judges the medians; "equal or better accuracy" is lensqc's RMS to the design within 1 % of
ICP's or below it. With --write-docs the table replaces the text between
<!-- bench:targets:begin --> and <!-- bench:targets:end --> in README.md and docs/performance.md.
"""

import argparse
import datetime
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

sys.dont_write_bytecode = True  # no __pycache__ in the source tree
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import icp_peer  # noqa: E402  (the peer; needs open3d only when it runs)

BEGIN, END = "<!-- bench:targets:begin -->", "<!-- bench:targets:end -->"
DOCS = ("README.md", "docs/performance.md")
STEP_1M_MM, STEP_10M_MM = 0.0531, 0.0168
ACCURACY_SLACK = 1.01  # lensqc's RMS within 1 % of the peer's counts as "equal"


def timed_check(lensqc, sample_dir, out, cache, extra=(), limit_kb=0):
    """One `lensqc check` under /usr/bin/time: (wall s, peak RSS MB, exit code, result or None,
    last stderr line)."""
    cmd = ["/usr/bin/time", "-f", "%M", "-o", out + ".rss", lensqc, "check", "--quiet",
           "--design", os.path.join(sample_dir, "design.step"),
           "--measured", os.path.join(sample_dir, "measured.xyz"), "--probe-radius", "1",
           "--index", "1.53", "--out", out, "--cache-dir", cache] + list(extra)
    if limit_kb:
        cmd = ["bash", "-c", 'ulimit -v %d && exec "$@"' % limit_kb, "check"] + cmd
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    try:
        with open(out + ".rss") as f:
            rss = int(f.read().split()[-1]) / 1024
    except (OSError, ValueError, IndexError):
        rss = float("nan")
    result = None
    if os.path.exists(os.path.join(out, "result.json")):
        with open(os.path.join(out, "result.json")) as f:
            result = json.load(f)
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    return wall, rss, proc.returncode, result, err[-1] if err else ""


def best_median(values):
    if len(values) == 1:
        return "%.3f s" % values[0]
    return "best %.3f s, median %.3f s" % (min(values), statistics.median(values))


def met(values, target):
    if statistics.median(values) <= target:
        return "met"
    return "met at best" if min(values) <= target else "NOT met"


def truth_of(sample_dir):
    with open(os.path.join(sample_dir, "truth.json")) as f:
        return json.load(f)


def points_of(sample_dir):
    return truth_of(sample_dir).get("measurement", {}).get("points", 0)


def generate(lensqc, sample_dir, step_mm):
    if not os.path.exists(os.path.join(sample_dir, "truth.json")):
        print("generating %s (step %g mm) ..." % (sample_dir, step_mm), file=sys.stderr)
        subprocess.run([lensqc, "make-sample", "--quiet", "--kind", "progressive", "--no-iges",
                        "--step-mm", str(step_mm), "--out", sample_dir], check=True,
                       stdout=subprocess.DEVNULL)


def deviation_vs_truth(result, sample_dir):
    d = result["deviation"]
    t = truth_of(sample_dir)["true_deviation"]
    return ("deviation RMS %.3f / PV %.3f µm (truth without outliers: %.3f / %.3f), %s"
            % (d["rms_um"], d["pv_um"], t["rms_um_without_outliers"],
               t["max_um_without_outliers"] - t["min_um_without_outliers"], result["verdict"]))


def big_rows(args, work, sample_dir, step_mm, runs, target_s, target_mb, extra, limit_kb,
             warm=True):
    generate(args.lensqc, sample_dir, step_mm)
    n = points_of(sample_dir)
    cache = os.path.join(args.data, "cache")
    label = "`lensqc check`, %s points (`--deviations-format auto`)" % format(n, ",").replace(",", " ")
    if warm:  # an untimed run fills the tessellation cache
        timed_check(args.lensqc, sample_dir, os.path.join(work, "fill"), cache, extra)
    walls, rss, last = [], [], None
    for k in range(runs):
        w, m, rc, result, err = timed_check(args.lensqc, sample_dir, os.path.join(work, "big%d" % k),
                                            cache, extra, limit_kb)
        if result is None:
            why = ("exit %d%s" % (rc, ": " + err if err else "")) if rc >= 0 else "killed (signal %d)" % -rc
            return [(label + ": ≤ %g s, ≤ %g MB" % (target_s, target_mb),
                     "not checked after %.1f s, peak RSS %.0f MB: %s" % (w, m, why), "—", "NOT met")]
        walls.append(w)
        rss.append(m)
        last = result
    acc = deviation_vs_truth(last, sample_dir)
    return [(label + ", process start to every output written: ≤ %g s" % target_s,
             "%s (%d run%s%s); %s" % (best_median(walls), runs, "s" if runs > 1 else "",
                                       "" if warm else ", cold cache", acc), "—",
             met(walls, target_s)),
            ("… its peak RSS: ≤ %g MB" % target_mb, "%.0f MB" % max(rss), "—",
             "met" if max(rss) <= target_mb else "NOT met")]


def residual(result, sample_dir):
    return "residual RMS %.3f µm (truth %.3f)" % (
        result["registration"]["residual_rms_um"],
        truth_of(sample_dir)["true_deviation"]["rms_um_without_outliers"])


def accuracy_text(a):
    return "%.0f µrad / %.1f µm from the true pose, RMS %.4f µm" % (
        a["rotation_urad"], a["translation_um"], a["rms_um"])


def sample_rows(args, work, name, cold_target, warm_target, reg_factor, peer_ok):
    """Cold and warm checks of a committed sample, and its registration against the peer."""
    sdir = os.path.join("samples", name)
    n = points_of(sdir)
    rows = []
    cold, warm, last = [], [], {}
    for k in range(args.runs):
        w, _, _, last["cold"], _ = timed_check(args.lensqc, sdir, os.path.join(work, "cold%d" % k),
                                               os.path.join(work, "cache-cold%d" % k))
        cold.append(w)
    label = "`lensqc check`, %s points (%s), process start to report.png written" % (
        format(n, ",").replace(",", " "), name)

    def on_check(wall, result):
        warm.append(wall)
        last["warm"] = result
    if peer_ok:
        cmp = icp_peer.compare(args.lensqc, sdir, args.runs, os.path.join(work, "peer-" + name),
                               on_check)
    else:
        cache = os.path.join(work, "cache-warm")
        icp_peer.lensqc_check(args.lensqc, sdir, os.path.join(work, "fill"), cache)
        for k in range(args.runs):
            on_check(*icp_peer.lensqc_check(args.lensqc, sdir, os.path.join(work, "w%d" % k), cache))
    res = {k: residual(r, sdir) if r else "not checked" for k, r in last.items()}
    if warm_target is None:
        rows.append((label + ": ≤ %g s" % cold_target,
                     "cold: %s; warm: %s; %s" % (best_median(cold), best_median(warm), res["warm"]),
                     "—", "cold %s, warm %s" % (met(cold, cold_target), met(warm, cold_target))))
    else:
        rows.append((label + ", cold: ≤ %g s" % cold_target,
                     "%s; %s" % (best_median(cold), res["cold"]), "—", met(cold, cold_target)))
        rows.append((label + ", warm: ≤ %g s" % warm_target,
                     "%s; %s" % (best_median(warm), res["warm"]), "—", met(warm, warm_target)))
    what = "≤ half of" if reg_factor == 0.5 else "no slower than"
    target = "… its registration %s Open3D ICP's time, at equal or better accuracy" % what
    if not peer_ok:
        rows.append((target, "—", "peer not available (python3-open3d not installed)", "—"))
        return rows
    lq, icp = cmp["lensqc_seconds"], cmp["icp_seconds"]
    acc = cmp["accuracy"]
    ok_time = lq["median"] <= reg_factor * icp["median"]
    ok_acc = acc["lensqc"]["rms_um"] <= ACCURACY_SLACK * acc["icp"]["rms_um"]
    rows.append((target,
                 "stages best %.3f s, median %.3f s; %s" % (lq["best"], lq["median"],
                                                           accuracy_text(acc["lensqc"])),
                 "ICP best %.3f s, median %.3f s; %s (truth: RMS %.4f µm; %d target points)"
                 % (icp["best"], icp["median"], accuracy_text(acc["icp"]), acc["truth"]["rms_um"],
                    cmp["target_points"]),
                 "met" if ok_time and ok_acc else
                 "NOT met (%s)" % ", ".join(w for w, bad in (("time", not ok_time),
                                                             ("accuracy", not ok_acc)) if bad)))
    return rows


def git_commit():
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def render(rows, load_before, load_after, args, started):
    out = ["Measured by `bench/qc/targets.sh --runs %d%s` on %s UTC: %d cores, load average %s "
           "before and %s after; this tree at %s; binary `%s` (built %s UTC)."
           % (args.runs, " --with-10m" if args.with_10m else "", started, os.cpu_count(),
              load_before, load_after, git_commit(), args.lensqc,
              datetime.datetime.utcfromtimestamp(os.path.getmtime(args.lensqc))
              .strftime("%Y-%m-%d %H:%M")), "",
           "| target | lensqc's figure | peer's figure | met? |", "|---|---|---|---|"]
    out += ["| %s | %s | %s | %s |" % r for r in rows]
    return "\n".join(out)


def write_docs(table):
    for path in DOCS:
        with open(path, encoding="utf-8") as f:
            text = f.read()
        a, b = text.find(BEGIN), text.find(END)
        if a < 0 or b < a:
            raise SystemExit("targets: %s has no %s ... %s markers" % (path, BEGIN, END))
        with open(path, "w", encoding="utf-8") as f:
            f.write(text[:a + len(BEGIN)] + "\n" + table + "\n" + text[b:])
        print("wrote the table into %s" % path, file=sys.stderr)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per series (best and median)")
    ap.add_argument("--with-10m", action="store_true", help="also the ~10 M-point check, once")
    ap.add_argument("--no-1m", action="store_true", help="skip the 1 M-point check")
    ap.add_argument("--write-docs", action="store_true",
                    help="replace the marked table in README.md and docs/performance.md")
    ap.add_argument("--lensqc", default="build/src/cli/lensqc")
    ap.add_argument("--data", default=os.environ.get("LENSQC_BENCH_DATA",
                                                     "/tmp/lensqc-memory-bench"))
    ap.add_argument("--ulimit-v-mb", type=int, default=12000,
                    help="virtual memory limit of the 10 M-point check")
    ap.add_argument("--max-memory-mb-10m", type=int, default=6000,
                    help="lensqc's --max-memory-mb for the 10 M-point check")
    args = ap.parse_args()
    os.chdir(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
    if not os.access("/usr/bin/time", os.X_OK):
        raise SystemExit("targets: needs /usr/bin/time (apt-get install time)")
    args.lensqc = os.path.abspath(args.lensqc) if os.path.exists(args.lensqc) else args.lensqc
    try:
        import open3d  # noqa: F401
        peer_ok = True
    except ImportError:
        peer_ok = False
    started = datetime.datetime.utcnow().strftime("%Y-%m-%d %H:%M")
    load_before = " ".join(open("/proc/loadavg").read().split()[:3])
    rows = []
    with tempfile.TemporaryDirectory(prefix="lensqc_targets_") as work:
        if not args.no_1m:
            rows += big_rows(args, work, os.path.join(args.data, "pal-1M"), STEP_1M_MM, args.runs,
                             3, 500, ["--deviations-format", "auto"], 0)
        if args.with_10m:
            rows += big_rows(args, work, os.path.join(args.data, "pal-10M"), STEP_10M_MM, 1, 30,
                             4096, ["--deviations-format", "auto", "--max-memory-mb",
                                    str(args.max_memory_mb_10m),
                                    "--progress"], args.ulimit_v_mb * 1024, warm=False)
        else:
            rows.append(("`lensqc check`, ~10 M points: ≤ 30 s and ≤ 4 GB", "not run (`--with-10m`)",
                         "—", "—"))
        rows += sample_rows(args, work, "pal", 0.25, 0.15, 0.5, peer_ok)
        rows += sample_rows(args, work, "pal-40k", 0.6, None, 1.0, peer_ok)
    load_after = " ".join(open("/proc/loadavg").read().split()[:3])
    table = render(rows, load_before, load_after, args, started)
    print(table)
    if args.write_docs:
        write_docs(table)


if __name__ == "__main__":
    main()
