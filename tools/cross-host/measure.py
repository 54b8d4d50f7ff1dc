#!/usr/bin/env python3
"""The README's cross-host table, from one run of this build.

Makes two hosts on this machine as the cross-host test does (two network
namespaces joined by a veth pair, each half in a mount namespace with its own
tmpfs on /dev/shm and /tmp/iceoryx2), then runs the circle:
  - on one host (the whole stack), once per lead;
  - split: safety + arm_sim on host A, planner + IK on host B, once per lead;
  - split with host A's end of the link down for 1 s (--drop), at the last lead.
and prints a Markdown table. Needs root, ip (iproute2), unshare, and
target/release/polyarm and polyarm-link (cargo build --release --workspace).
Standard library only.

    sudo python3 tools/cross-host/measure.py --leads 2,4,8 --out /tmp/xhost
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
POLYARM = ROOT / "target" / "release" / "polyarm"
SCRIPT = ("mount -t tmpfs -o size=256m polyarm-shm /dev/shm && mkdir -p /tmp/iceoryx2 "
          "&& mount -t tmpfs polyarm-iox2 /tmp/iceoryx2 && exec \"$@\"")


def sh(*cmd):
    subprocess.run(cmd, check=True, capture_output=True)


class Hosts:
    def __init__(self):
        pid = os.getpid() % 100000
        self.names = [f"pm{pid}a", f"pm{pid}b"]
        self.veth = [f"m{pid}a", f"m{pid}b"]
        self.addr = ["10.214.1.1", "10.214.1.2"]
        for n in self.names:
            sh("ip", "netns", "add", n)
        sh("ip", "link", "add", self.veth[0], "type", "veth", "peer", "name", self.veth[1])
        for i in range(2):
            sh("ip", "link", "set", self.veth[i], "netns", self.names[i])
            sh("ip", "-n", self.names[i], "addr", "add", f"{self.addr[i]}/24", "dev", self.veth[i])
            sh("ip", "-n", self.names[i], "link", "set", self.veth[i], "up")
            sh("ip", "-n", self.names[i], "link", "set", "lo", "up")

    def start(self, host, args, log):
        return subprocess.Popen(
            ["ip", "netns", "exec", self.names[host], "unshare", "--mount", "--propagation",
             "private", "sh", "-c", SCRIPT, "sh", str(POLYARM), *args],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=open(log, "w"))

    def close(self):
        for n in self.names:
            subprocess.run(["ip", "netns", "del", n], capture_output=True)


def load(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


EXTRA = []


def common(ns, lead, out, summary):
    return ["run", "--task", "circle", "--no-record", "--no-figures", "--set", f'namespace="{ns}"',
            "--set", f"lead_ms={lead}", "--out", str(out), "--summary", str(summary), *EXTRA]


def local_run(hosts, lead, out):
    """The whole stack on host A alone, in its own mount namespace like the halves."""
    summary = out / f"local-{lead}.json"
    p = hosts.start(0, common(f"xl{lead}", lead, out / "runs", summary), out / f"local-{lead}.log")
    p.wait(timeout=180)
    return load(summary)


def split_run(hosts, lead, out, drop=False):
    tag = f"split-{lead}" + ("-drop" if drop else "")
    endpoint = f"tcp/{hosts.addr[0]}:7447"
    sa, sb = out / f"{tag}-a.json", out / f"{tag}-b.json"
    ns = f"xs{lead}{'d' if drop else ''}"
    runs = out / "runs" / tag
    a = hosts.start(0, common(ns, lead, runs, sa) + [
        "--only", "arm_sim,safety", "--link", "zenoh", "--listen", endpoint], out / f"{tag}-a.log")
    b = hosts.start(1, common(ns, lead, runs, sb) + [
        "--only", "planner,ik", "--link", "zenoh", "--connect", endpoint], out / f"{tag}-b.log")
    if drop:
        def closed():
            return any("loop closed" in log.read_text() for log in runs.glob("*/arm_sim.log"))
        deadline = time.time() + 60
        while time.time() < deadline and not closed():
            time.sleep(0.02)
        time.sleep(1.0)
        sh("ip", "-n", hosts.names[0], "link", "set", hosts.veth[0], "down")
        time.sleep(1.0)
        sh("ip", "-n", hosts.names[0], "link", "set", hosts.veth[0], "up")
    a.wait(timeout=180)
    b.wait(timeout=180)
    return load(sa), load(sb)


def us(v):
    return "-" if v is None else f"{v / 1000:.0f}"


def ms(v):
    return "-" if v is None else f"{v / 1e6:.2f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--leads", default="2,4,8")
    ap.add_argument("--out", default="/tmp/polyarm-cross-host")
    ap.add_argument("--render", action="store_true",
                    help="print the table again from the summaries already in --out")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="passed to every polyarm run, e.g. link.zenoh_config=\"f.json5\"")
    args = ap.parse_args()
    for kv in args.set:
        EXTRA.extend(["--set", kv])
    if os.geteuid() != 0 and not args.render:
        sys.exit("measure.py: network and mount namespaces need root")
    if not POLYARM.exists() or not POLYARM.with_name("polyarm-link").exists():
        sys.exit("measure.py: build first: cargo build --release --workspace")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    leads = [int(x) for x in args.leads.split(",")]
    if args.render:
        rows = []
        for lead in leads:
            rows.append(("one host", lead, load(out / f"local-{lead}.json"), None))
            rows.append(("two hosts", lead, load(out / f"split-{lead}-a.json"),
                         load(out / f"split-{lead}-b.json")))
        rows.append(("two hosts, link down 1 s", leads[-1],
                      load(out / f"split-{leads[-1]}-drop-a.json"),
                      load(out / f"split-{leads[-1]}-drop-b.json")))
        render(rows, "")
        return
    hosts = Hosts()
    rows = []
    try:
        for lead in leads:
            rows.append(("one host", lead, local_run(hosts, lead, out), None))
            a, b = split_run(hosts, lead, out)
            rows.append(("two hosts", lead, a, b))
        a, b = split_run(hosts, leads[-1], out, drop=True)
        rows.append(("two hosts, link down 1 s", leads[-1], a, b))
    finally:
        hosts.close()
    git = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True).stdout.strip()
    render(rows, git)


def render(rows, git):
    print(f"commit {git or '(as recorded)'}, circle task (3 s, 1 kHz), one run per row\n")
    print("| run | lead | ok A / B | lost | limit violations | stale stops | lead misses "
          "| sense→act e2e p50 / p99, µs |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for name, lead, a, b in rows:
        viol = sum((v or {}).get("count", 0) for v in (a.get("limit_violations") or {}).values())
        e2e = (a.get("latency_ns") or {}).get("end_to_end") or {}
        ok = f"{a.get('ok')}" + (f" / {b.get('ok')}" if b is not None else "")
        print(f"| {name} | {lead} | {ok} | {a.get('lost_cycles')} | {viol} | {a.get('stale_stops')} "
              f"| {a.get('lead_misses')} | {us(e2e.get('p50'))} / {us(e2e.get('p99'))} |")
    print()
    print("| run | lead | link A→B, state p50 / p99, µs | link B→A, reference p50 / p99, µs "
          "| round trip on A p50 / p99 / max, ms | lead it needs, cycles (p99 / max) "
          "| longest gap B→A, ms |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, lead, a, b in rows:
        if b is None:
            continue
        ref = a["link"]["inbound"]["ik/reference"]
        state = b["link"]["inbound"]["arm/state"]
        rt = ref.get("round_trip_ns") or {}
        period = 1e9 / (a.get("rate_hz") or 1000.0)
        need = " / ".join(str(math.ceil(rt[k] / period)) for k in ("p99", "max")) if rt else "-"
        print(f"| {name} | {lead} | {us(state['latency_ns']['p50'])} / {us(state['latency_ns']['p99'])} "
              f"| {us(ref['latency_ns']['p50'])} / {us(ref['latency_ns']['p99'])} "
              f"| {' / '.join(ms(rt.get(k)) for k in ('p50', 'p99', 'max'))} | {need} "
              f"| {ref['longest_gap_ms']:.1f} |")
    for name, lead, a, b in rows:
        for s in (a, b):
            if s and not s.get("ok"):
                print(f"{name}, lead {lead}: {s.get('problems')}")


if __name__ == "__main__":
    main()
