#!/usr/bin/env python3
"""Summarises the output of tools/bench/ab_torch.sh: per round and as
medians, our time / PyTorch's for each row the script measures.

    python3 tools/bench/ab_summary.py runs/bench14/ab_final.txt
"""
import re
import statistics
import sys

ROWS = [
    ("step 128x160", r"^\| 128x160 \|(?: [\d.]+ \|){4} ([\d.]+) \|$", r"^split:128x160 step (\d+) ms"),
    ("step 240x320", r"^\| 240x320 \* \|(?: [\d.]+ \|){4} ([\d.]+) \|$", r"^split:240x320 step (\d+) ms"),
    ("inference 128x160", r"^\| 128x160 \| [\d.]+ \| ([\d.]+) \|$", r"^infer:128x160 frame ([\d.]+) ms"),
    ("inference 240x320", r"^\| 240x320 \* \| [\d.]+ \| ([\d.]+) \|$", r"^infer:240x320 frame ([\d.]+) ms"),
]
FRAME_STEAL = r"^infer:(\d+x\d+) frame .*host steal (\d+) %"
# "CPU 72 %" or, from the current bench, "CPU 72 % (host steal 30 %)".
CPU = r"^split:(\d+x\d+) step .*CPU (\d+) %(?: \(host steal (\d+) %\))?"


def main(path):
    lines = open(path).read().splitlines()
    print("| row | ours, ms per round | PyTorch, ms per round | ratio per round | medians, ours / PyTorch (ratio) | median of ratios |")
    print("|---|---|---|---|---|---|")
    for name, torch_re, ours_re in ROWS:
        t = [float(m.group(1)) for l in lines if (m := re.match(torch_re, l))]
        o = [float(m.group(1)) for l in lines if (m := re.match(ours_re, l))]
        if not t or len(t) != len(o):
            continue
        r = [a / b for a, b in zip(o, t)]
        mo, mt = statistics.median(o), statistics.median(t)
        fmt = lambda v: ", ".join(f"{x:g}" for x in v)
        print(
            f"| {name} | {fmt(o)} | {fmt(t)} | {', '.join(f'{x:.2f}' for x in r)} |"
            f" {mo:g} / {mt:g} ({mo / mt:.2f}×) | {statistics.median(r):.2f}× |"
        )
    cpu, steal, frame_steal = {}, {}, {}
    for l in lines:
        if m := re.match(CPU, l):
            cpu.setdefault(m.group(1), []).append(int(m.group(2)))
            if m.group(3) is not None:
                steal.setdefault(m.group(1), []).append(int(m.group(3)))
        elif m := re.match(FRAME_STEAL, l):
            frame_steal.setdefault(m.group(1), []).append(int(m.group(2)))
    for size, v in frame_steal.items():
        print(f"\nhost steal over the {size} frames: {', '.join(map(str, v))} % (median {statistics.median(v):g} %)")
    for size, v in cpu.items():
        print(f"\nCPU busy over the {size} step: {', '.join(map(str, v))} % (median {statistics.median(v):g} %)")
        if len(steal.get(size, [])) == len(v):
            s = steal[size]
            free = [100 * c / (100 - h) for c, h in zip(v, s) if h < 100]
            print(
                f"host steal over the {size} step: {', '.join(map(str, s))} % (median {statistics.median(s):g} %);"
                f" busy as a share of the time the host left us: median {statistics.median(free):.0f} %"
            )


if __name__ == "__main__":
    main(sys.argv[1])
