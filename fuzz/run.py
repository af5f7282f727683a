#!/usr/bin/env python3
"""Runs fuzz targets under AFL++ until each has used a number of CPU-seconds.

The issue asks for CPU-hours, not wall-clock hours: on a shared machine at `nice -n 19` a
fuzzer only gets idle CPU, so `afl-fuzz -V` (wall seconds) would say nothing about the work
done. This tool starts `afl-fuzz` for one target at a time in each of `--jobs` slots, sums
the CPU time of its process tree (afl-fuzz, its fork server and the fork server's
children) from /proc, and stops it with SIGINT once the target's total reaches
`--cpu-seconds`, or at `--stop-at`. Each target's CPU-seconds accumulate in
`out/TARGET/cpu_seconds` across runs, so a run resumes (`-i -`) where the last one stopped.
Every stop appends one row to `out/runs.csv` with AFL++'s counters.

    python3 fuzz/run.py --jobs 2 --cpu-seconds 3600 --stop-at 18:00 clicks_json store
"""

import argparse
import csv
import datetime as dt
import glob
import os
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
TICK = os.sysconf("SC_CLK_TCK")
FIELDS = [
    "date",
    "target",
    "cpu_s_run",
    "cpu_s_total",
    "wall_s",
    "stopped_by",
    "execs_done",
    "execs_per_cpu_s",
    "corpus_count",
    "bitmap_cvg",
    "stability",
    "saved_crashes",
    "saved_hangs",
    "afl_version",
]


def afl_fuzz():
    """cargo-afl's AFL++ (the one the targets' runtime comes from), else afl-fuzz on PATH."""
    if os.environ.get("AFL_FUZZ"):
        return os.environ["AFL_FUZZ"]
    found = sorted(
        glob.glob(os.path.expanduser("~/.local/share/afl.rs/rustc-*/afl.rs-*/afl/bin/afl-fuzz"))
    )
    return found[-1] if found else "afl-fuzz"


def stat_times(pid):
    """(ppid, utime+stime+cutime+cstime in ticks) of a live process, or None."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    # The command name is in parentheses and may hold spaces: split after the last one.
    rest = text[text.rindex(")") + 2 :].split()
    # rest[0] is field 3 (state); utime..cstime are fields 14..17.
    return int(rest[1]), sum(int(x) for x in rest[11:15])


def tree_cpu_seconds(root):
    """CPU-seconds of `root` and its live descendants, with what each has reaped: a fork
    server's finished children are in its cutime/cstime, a finished fork server in
    afl-fuzz's."""
    procs = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            t = stat_times(int(name))
            if t:
                procs[int(name)] = t
    children = {}
    for pid, (ppid, _) in procs.items():
        children.setdefault(ppid, []).append(pid)
    total, stack = 0, [root]
    while stack:
        pid = stack.pop()
        if pid in procs:
            total += procs[pid][1]
            stack.extend(children.get(pid, []))
    return total / TICK


def read_stats(path):
    stats = {}
    try:
        with open(path) as f:
            for line in f:
                k, _, v = line.partition(":")
                stats[k.strip()] = v.strip()
    except OSError:
        pass
    return stats


def cpu_so_far(out):
    """The CPU-seconds a target's earlier runs used (`out/TARGET/cpu_seconds`)."""
    try:
        with open(os.path.join(out, "cpu_seconds")) as f:
            return float(f.read().strip() or 0)
    except OSError:
        return 0.0


def parse_stop_at(text):
    """HH:MM (UTC, today or tomorrow) or an ISO time, as a Unix time."""
    if text is None:
        return None
    now = dt.datetime.now(dt.timezone.utc)
    try:
        t = dt.datetime.strptime(text, "%H:%M").time()
        at = dt.datetime.combine(now.date(), t, tzinfo=dt.timezone.utc)
        if at < now:
            at += dt.timedelta(days=1)
    except ValueError:
        at = dt.datetime.fromisoformat(text)
        if at.tzinfo is None:
            at = at.replace(tzinfo=dt.timezone.utc)
    return at.timestamp()


class Run:
    """One afl-fuzz process for one target."""

    def __init__(self, target, args):
        self.target = target
        self.out = os.path.join(args.out, target)
        self.budget_file = os.path.join(self.out, "cpu_seconds")
        self.before = cpu_so_far(self.out)
        self.goal = args.cpu_seconds
        resume = os.path.isdir(os.path.join(self.out, "default", "queue"))
        binary = os.path.join(args.target_dir, "release", target)
        cmd = ["nice", "-n", str(args.nice), afl_fuzz()]
        cmd += ["-i", "-" if resume else os.path.join(HERE, "corpus", target)]
        cmd += ["-o", self.out, "-m", str(args.mem_mb), "--", binary]
        env = dict(os.environ)
        env.update(
            AFL_SKIP_CPUFREQ="1",
            AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES="1",
            AFL_NO_UI="1",
            AFL_NO_AFFINITY="1",
            AFL_AUTORESUME="1",
        )
        os.makedirs(self.out, exist_ok=True)
        self.log = open(os.path.join(self.out, "afl-fuzz.log"), "ab")
        self.start = time.time()
        print(f"{target}: {'resuming' if resume else 'starting'} at {self.before:.0f} of "
              f"{self.goal:.0f} CPU-s: {' '.join(cmd)}", flush=True)
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        # nice execs afl-fuzz in place, so the child's pid is afl-fuzz's.
        self.cpu = 0.0

    def used(self):
        if self.proc.poll() is None:
            self.cpu = max(self.cpu, tree_cpu_seconds(self.proc.pid))
        return self.before + self.cpu

    def stop(self, why):
        """SIGINT (afl-fuzz writes its stats and kills its fork server), then SIGKILL."""
        self.used()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.log.close()
        total = self.before + self.cpu
        with open(self.budget_file, "w") as f:
            f.write(f"{total:.1f}\n")
        s = read_stats(os.path.join(self.out, "default", "fuzzer_stats"))
        execs = int(s.get("execs_done", "0") or 0)
        row = {
            "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "target": self.target,
            "cpu_s_run": f"{self.cpu:.0f}",
            "cpu_s_total": f"{total:.0f}",
            "wall_s": f"{time.time() - self.start:.0f}",
            "stopped_by": why,
            "execs_done": execs,
            "execs_per_cpu_s": f"{execs / total:.0f}" if total else "",
            "corpus_count": s.get("corpus_count", s.get("paths_total", "")),
            "bitmap_cvg": s.get("bitmap_cvg", ""),
            "stability": s.get("stability", ""),
            "saved_crashes": s.get("saved_crashes", s.get("unique_crashes", "")),
            "saved_hangs": s.get("saved_hangs", s.get("unique_hangs", "")),
            "afl_version": s.get("afl_version", ""),
        }
        runs = os.path.join(os.path.dirname(self.out), "runs.csv")
        new = not os.path.exists(runs)
        with open(runs, "a", newline="") as f:
            w = csv.DictWriter(f, FIELDS)
            if new:
                w.writeheader()
            w.writerow(row)
        print(f"{self.target}: stopped ({why}): " + ", ".join(f"{k}={row[k]}" for k in FIELDS[2:]),
              flush=True)


def status(out):
    """One line per target in `out`: CPU-seconds so far (a live run's included) and its
    counters."""
    for stats_file in sorted(glob.glob(os.path.join(out, "*", "default", "fuzzer_stats"))):
        target_out = os.path.dirname(os.path.dirname(stats_file))
        s = read_stats(stats_file)
        pid = int(s.get("fuzzer_pid", "0") or 0)
        live = pid > 0 and stat_times(pid) is not None
        cpu = cpu_so_far(target_out) + (tree_cpu_seconds(pid) if live else 0.0)
        keys = ["execs_done", "corpus_count", "bitmap_cvg", "stability", "saved_crashes",
                "saved_hangs"]
        print(f"{os.path.basename(target_out)}: {'running' if live else 'stopped'}, "
              f"{cpu:.0f} CPU-s, " + ", ".join(f"{k}={s.get(k, '')}" for k in keys))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("targets", nargs="*", help="target names (corpus folders), in order")
    ap.add_argument("--status", action="store_true",
                    help="print each target's CPU-seconds and counters in --out, and exit")
    ap.add_argument("--cpu-seconds", type=float, default=3600.0,
                    help="each target's total CPU-seconds, over all its runs (default 3600)")
    ap.add_argument("--jobs", type=int, default=2, help="targets fuzzed at once (default 2)")
    ap.add_argument("--stop-at", help="stop every run then: HH:MM UTC or an ISO time")
    ap.add_argument("--nice", type=int, default=19, help="niceness (default 19)")
    ap.add_argument("--mem-mb", type=int, default=1024,
                    help="afl-fuzz -m: a target past it counts as a crash (default 1024)")
    ap.add_argument("--out", default=os.path.join(HERE, "out"), help="default fuzz/out")
    ap.add_argument("--target-dir", default=os.path.join(HERE, "target"),
                    help="cargo target folder of `cargo afl build --release --features afl`")
    ap.add_argument("--poll", type=float, default=5.0, help="seconds between checks")
    args = ap.parse_args()
    if args.status:
        return status(args.out)
    if not args.targets:
        ap.error("name at least one target")
    for t in args.targets:
        if not os.path.isdir(os.path.join(HERE, "corpus", t)):
            sys.exit(f"error: target {t!r}: no folder {os.path.join(HERE, 'corpus', t)}")
        if not os.access(os.path.join(args.target_dir, "release", t), os.X_OK):
            sys.exit(f"error: target {t!r}: no binary in {args.target_dir}/release; "
                     "run `cargo afl build --release --features afl` in fuzz/")
    stop_at = parse_stop_at(args.stop_at)
    queue, running = list(args.targets), []
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    while queue or running:
        late = stop_at is not None and time.time() >= stop_at
        if interrupted or late:
            for r in running:
                r.stop("signal" if interrupted else "stop-at")
            print(f"not run: {' '.join(queue)}" if queue else "all targets run", flush=True)
            return
        while queue and len(running) < args.jobs:
            t = queue.pop(0)
            done = cpu_so_far(os.path.join(args.out, t))
            if done >= args.cpu_seconds:
                print(f"{t}: already has {done:.0f} CPU-s", flush=True)
                continue
            running.append(Run(t, args))
        for r in list(running):
            if r.proc.poll() is not None:
                r.stop(f"exited {r.proc.returncode}")
                running.remove(r)
            elif r.used() >= r.goal:
                r.stop("cpu-seconds")
                running.remove(r)
        time.sleep(args.poll)


if __name__ == "__main__":
    main()
