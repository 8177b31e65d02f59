#!/usr/bin/env python3
"""Samples every 3 s: load average, and for each bench process (viewdex-bench,
bench_reference.py) its CPU time (utime+stime, s), VmRSS and VmHWM (MB)."""
import os, sys, time
out = open(sys.argv[1], "a", buffering=1)
stop = sys.argv[2]
tck = os.sysconf("SC_CLK_TCK")
out.write("time loadavg1 pid tag cpu_s rss_mb hwm_mb\n")
while not os.path.exists(stop):
    now = time.strftime("%H:%M:%S")
    la = open("/proc/loadavg").read().split()[0]
    seen = False
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            cmd = open(f"/proc/{p}/cmdline", "rb").read().split(b"\0")
            exe = cmd[0].decode(errors="replace")
            args = b" ".join(cmd).decode(errors="replace")
            if exe.endswith("viewdex-bench"):
                tag = "viewdex:" + args.split("--out ")[-1].split()[0].rsplit("/", 1)[-1]
            elif "bench_reference.py" in args and "python" in exe:
                tag = "ref:" + args.split("--libs ")[-1].split()[0]
            else:
                continue
            st = open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()
            cpu = (int(st[11]) + int(st[12])) / tck
            rss = hwm = 0
            for l in open(f"/proc/{p}/status"):
                if l.startswith("VmRSS:"): rss = int(l.split()[1]) / 1024
                if l.startswith("VmHWM:"): hwm = int(l.split()[1]) / 1024
            out.write(f"{now} {la} {p} {tag} {cpu:.2f} {rss:.0f} {hwm:.0f}\n")
            seen = True
        except (OSError, IndexError, ValueError):
            pass
    if not seen:
        out.write(f"{now} {la} - - - - -\n")
    time.sleep(3)
