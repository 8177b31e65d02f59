#!/usr/bin/env python3
"""Build one viewdex index on a Ray cluster: N partitions in parallel, then merge.

Each partition is a Ray task that runs

    viewdex build-index COLLECTION -o WORK/part-I-of-N --partition I/N [EXTRA...]

(the models whose stable hash of the model id falls in partition I of N).
When all N are built, the driver joins them with `viewdex merge` into OUT and
checks OUT with `viewdex verify`.

    # a local Ray cluster on this machine (the default)
    python3 tools/ray_build.py fixtures/shapenet -o /tmp/index -n 4 -- --model-dir fixtures/models

    # an existing cluster; WORK must be storage every node sees at the same path
    python3 tools/ray_build.py /shared/shapenet -o /shared/index -n 64 \
        --address ray://head:10001 --viewdex /shared/bin/viewdex --cpus-per-task 8

    # nodes without shared storage: each partition comes back to the driver as a tar
    python3 tools/ray_build.py /data/shapenet -o /data/index -n 16 --address auto --copy-back

The collection, the binary and any file that EXTRA names (networks, taxonomy)
must exist at the same path on every node. Relative paths in EXTRA are taken
from the driver's working directory (the tasks run there when it exists on the
node).

Retries: a task that exits non-zero is run again up to --retries times with
`--resume`, so models already written are not redone; a task whose worker
process or node dies is rerun by Ray (max_retries), also resuming. Running the
same command again after a failure resumes every unfinished partition and
skips the finished ones (their `--resume` is a no-op).

Exit status: 0 when OUT is merged and verifies clean; 1 when a partition
failed after its retries, or merge or verify failed; 2 for usage errors.
Needs `ray` (tools/requirements-ray.txt).
"""

import argparse
import hashlib
import io
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

TAIL_BYTES = 4000  # how much of a failed build's stderr is reported


def part_name(i, n):
    return f"part-{i}-of-{n}"


def tail(data, limit=TAIL_BYTES):
    """The last `limit` bytes of a process's output, as text."""
    if isinstance(data, bytes):
        data = data[-limit:].decode("utf-8", "replace")
    else:
        data = data[-limit:]
    return "\n".join(line.rstrip() for line in data.rstrip().splitlines())


def _kill_with_parent():
    """A preexec_fn: the build dies with the Ray worker that started it, so a
    retry never races an orphan for the index's writer lock (Linux only)."""
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None

    def set_pdeathsig():
        prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG

    return set_pdeathsig


def _has_index_files(path):
    return os.path.isdir(path) and any(os.scandir(path))


def _tar_dir(path):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for entry in sorted(os.listdir(path)):
            tar.add(os.path.join(path, entry), arcname=entry)
    return buf.getvalue()


def build_partition(spec):
    """Body of one Ray task: build partition spec["i"] of spec["n"].

    Returns a dict (never raises for a failed build, so the driver can report
    the partition's stderr): ok, attempts, seconds, host, rc, stderr_tail, and
    with copy_back the partition's files as tar bytes.
    """
    t0 = time.monotonic()
    i, n = spec["i"], spec["n"]
    name = part_name(i, n)
    if spec["copy_back"]:
        # Node-local scratch, stable across retries on the same node so that
        # --resume finds the earlier attempt's work.
        key = hashlib.sha1(spec["out"].encode()).hexdigest()[:12]
        out = os.path.join(tempfile.gettempdir(), "viewdex-ray", key, name)
    else:
        out = os.path.join(spec["work"], name)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    cwd = spec["cwd"] if os.path.isdir(spec["cwd"]) else None
    result = {
        "i": i,
        "ok": False,
        "attempts": 0,
        "host": socket.gethostname(),
        "rc": None,
        "stderr_tail": "",
        "tar": None,
    }
    preexec = _kill_with_parent()
    for attempt in range(spec["retries"] + 1):
        cmd = [spec["viewdex"], "build-index", spec["collection"], "-o", out]
        cmd += ["--partition", f"{i}/{n}"] + spec["extra"]
        # An earlier attempt (this task's, Ray's rerun or an earlier run of the
        # driver) left files: continue it. On a finished index this is a no-op.
        if _has_index_files(out) and "--resume" not in spec["extra"]:
            cmd.append("--resume")
        result["attempts"] = attempt + 1
        try:
            p = subprocess.run(
                cmd,
                cwd=cwd,
                stdin=subprocess.DEVNULL,
                capture_output=True,
                preexec_fn=preexec,
            )
        except OSError as e:  # the binary is missing or not executable on this node
            result["rc"] = None
            result["stderr_tail"] = f"cannot run {spec['viewdex']}: {e}"
            break
        result["rc"] = p.returncode
        if p.returncode == 0:
            result["ok"] = True
            result["stderr_tail"] = ""
            break
        result["stderr_tail"] = tail(p.stderr) or tail(p.stdout)
        if attempt < spec["retries"]:
            time.sleep(min(2**attempt, 30))
    if result["ok"] and spec["copy_back"]:
        result["tar"] = _tar_dir(out)
        shutil.rmtree(out, ignore_errors=True)
        try:
            os.rmdir(os.path.dirname(out))  # once the run's last partition is sent
        except OSError:
            pass
    result["seconds"] = time.monotonic() - t0
    return result


def unpack(tar_bytes, dest):
    """Unpack a partition sent back with --copy-back into dest (replaced)."""
    if os.path.exists(dest):
        shutil.rmtree(dest)
    tmp = dest + ".unpacking"
    if os.path.exists(tmp):
        shutil.rmtree(tmp)
    os.makedirs(tmp)
    with tarfile.open(fileobj=io.BytesIO(tar_bytes), mode="r") as tar:
        if hasattr(tarfile, "data_filter"):
            tar.extractall(tmp, filter="data")
        else:  # Python before 3.11.4: no extraction filters
            for m in tar.getmembers():
                if not (m.isfile() or m.isdir()) or os.path.isabs(m.name) or ".." in m.name.split("/"):
                    raise ValueError(f"unexpected tar member {m.name!r}")
            tar.extractall(tmp)
    os.rename(tmp, dest)


def find_viewdex(given):
    if given:
        p = shutil.which(given) if os.sep not in given else given
        if not p or not os.path.isfile(p):
            die(f"--viewdex {given}: no such program")
        return os.path.abspath(p)
    p = shutil.which("viewdex")
    if p:
        return os.path.abspath(p)
    p = Path(__file__).resolve().parent.parent / "target" / "release" / "viewdex"
    if p.is_file():
        return str(p)
    die("no viewdex binary: none on PATH and no target/release/viewdex; pass --viewdex PATH")


def die(msg, code=2):
    print(f"ray_build: {msg}", file=sys.stderr)
    sys.exit(code)


def fmt_s(s):
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def parse_args(argv):
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1 :]
    else:
        extra = []
    ap = argparse.ArgumentParser(
        prog="ray_build.py",
        description="Build a viewdex index as N partitions on a Ray cluster, then merge and verify it.",
        epilog="Flags after `--` go to every `viewdex build-index` unchanged.",
    )
    ap.add_argument("collection", help="the model collection (same path on every node)")
    ap.add_argument("-o", "--output", metavar="OUT", required=True, help="the merged index (must not exist)")
    ap.add_argument("-n", "--partitions", metavar="N", type=int, required=True, help="number of partitions N")
    ap.add_argument(
        "--address",
        metavar="ADDR",
        help="an existing Ray cluster (`auto`, HOST:PORT, ray://HOST:PORT); default: start a local one",
    )
    ap.add_argument(
        "--viewdex",
        metavar="PATH",
        help="the viewdex binary (default: `viewdex` on PATH, else target/release/viewdex)",
    )
    ap.add_argument(
        "--work",
        metavar="DIR",
        help="where the partitions are built (default: OUT.parts); shared storage unless --copy-back",
    )
    ap.add_argument(
        "--copy-back",
        action="store_true",
        help="nodes do not share --work: build in node-local scratch, send each partition back as a tar",
    )
    ap.add_argument("--retries", metavar="R", type=int, default=2, help="retries per partition, resuming (default 2)")
    ap.add_argument(
        "--cpus-per-task",
        metavar="C",
        type=float,
        default=1,
        help="Ray CPUs per partition task (default 1); also the build's --threads unless given after --",
    )
    ap.add_argument(
        "--num-cpus",
        metavar="C",
        type=int,
        help="CPUs of the local cluster (default: all cores); ignored with --address",
    )
    ap.add_argument("--clean", action="store_true", help="remove the partitions after OUT verifies clean")
    a = ap.parse_args(argv)
    a.extra = extra
    if a.partitions < 1:
        ap.error("-n must be at least 1")
    if a.retries < 0:
        ap.error("--retries must be at least 0")
    if a.cpus_per_task <= 0:
        ap.error("--cpus-per-task must be positive")
    for flag in ("-o", "--output", "--partition"):
        if any(x == flag or x.startswith(flag + "=") for x in extra):
            ap.error(f"{flag} after `--`: ray_build.py sets it for each partition")
    return a


def init_ray(a):
    # No usage reports: a build needs no network beyond its cluster.
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        die("the `ray` package is missing: pip install -r tools/requirements-ray.txt")
    t0 = time.monotonic()
    if a.address:
        ray.init(address=a.address, logging_level=logging.WARNING, log_to_driver=False)
        where = f"cluster at {a.address}"
    else:
        if os.environ.pop("RAY_ADDRESS", None):
            print("ray_build: RAY_ADDRESS ignored: starting a local cluster (--address uses one)", flush=True)
        ray.init(
            num_cpus=a.num_cpus or os.cpu_count(),
            include_dashboard=False,
            _node_ip_address="127.0.0.1",
            logging_level=logging.WARNING,
            log_to_driver=False,
        )
        where = "local cluster"
    cpus = ray.cluster_resources().get("CPU", 0)
    nodes = sum(1 for nd in ray.nodes() if nd.get("Alive"))
    took = time.monotonic() - t0
    print(f"ray_build: {where}: {nodes} node(s), {cpus:g} CPUs, started in {took:.1f} s", flush=True)
    return ray


def wait_all(ray, pending, a, n, work, t0):
    """Waits for the partition tasks, printing a line as each one ends
    (elapsed, partitions done, ETA; a failure with its stderr's tail), and
    unpacks copied-back partitions into work. Returns the failed partitions."""
    done, failed = 0, []
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        ref = ready[0]
        i = pending.pop(ref)
        try:
            r = ray.get(ref)
        except ray.exceptions.RayError as e:  # crashed more often than max_retries
            r = {"ok": False, "attempts": a.retries + 1, "rc": None, "host": "?", "stderr_tail": str(e)}
        if r["ok"] and a.copy_back:
            try:
                unpack(r["tar"], os.path.join(work, part_name(i, n)))
            except (OSError, tarfile.TarError, ValueError) as e:
                r.update(ok=False, rc=None, stderr_tail=f"unpacking the copied-back partition: {e}")
        elapsed = time.monotonic() - t0
        if r["ok"]:
            done += 1
            eta = elapsed / done * (n - done) if done < n else 0.0
            retried = f", {r['attempts']} attempts" if r["attempts"] > 1 else ""
            print(
                f"ray_build: partition {i}/{n} done in {fmt_s(r['seconds'])} on {r['host']}{retried}; "
                f"{done}/{n} done, elapsed {fmt_s(elapsed)}, ETA {fmt_s(eta)}",
                flush=True,
            )
        else:
            failed.append(i)
            rc = "could not start" if r["rc"] is None else f"exit {r['rc']}"
            print(
                f"ray_build: partition {i}/{n} FAILED after {r['attempts']} attempt(s) ({rc}) on {r['host']}; "
                f"elapsed {fmt_s(elapsed)}; its stderr ends:",
                flush=True,
            )
            for line in (r["stderr_tail"] or "(empty)").splitlines():
                print(f"    {line}", flush=True)
    return failed


def main(argv):
    t_start = time.monotonic()
    a = parse_args(argv)
    viewdex = find_viewdex(a.viewdex)
    out = os.path.abspath(a.output)
    work = os.path.abspath(a.work or out + ".parts")
    collection = os.path.abspath(a.collection)
    if os.path.exists(out):
        die(f"{out} already exists; remove it or choose another -o")
    if not os.path.isdir(collection):
        if a.address:
            print(f"ray_build: note: {collection} is not here; the nodes must have it", flush=True)
        else:
            die(f"{collection}: no such folder")
    os.makedirs(work, exist_ok=True)
    extra = list(a.extra)
    if not any(x == "--threads" or x.startswith("--threads=") for x in extra):
        extra += ["--threads", str(max(1, int(a.cpus_per_task)))]

    ray = init_ray(a)
    n = a.partitions
    task = ray.remote(build_partition).options(
        num_cpus=a.cpus_per_task,
        max_retries=a.retries,  # the worker or its node died: Ray reruns it
        retry_exceptions=False,
    )
    base = {
        "n": n,
        "viewdex": viewdex,
        "collection": collection,
        "out": out,
        "work": work,
        "extra": extra,
        "retries": a.retries,
        "copy_back": a.copy_back,
        "cwd": os.getcwd(),
    }
    t0 = time.monotonic()
    pending = {task.remote(dict(base, i=i)): i for i in range(n)}
    print(
        f"ray_build: {n} partition(s) of {collection} into {work}"
        f"{' (copied back)' if a.copy_back else ''}, {a.retries} retries each",
        flush=True,
    )
    try:
        failed = wait_all(ray, pending, a, n, work, t0)
    finally:
        ray.shutdown()
    if failed:
        names = ", ".join(str(i) for i in sorted(failed))
        print(
            f"ray_build: {len(failed)} of {n} partition(s) failed ({names}); the finished ones are kept in {work}: "
            f"run the same command again to resume",
            file=sys.stderr,
        )
        return 1

    parts = [os.path.join(work, part_name(i, n)) for i in range(n)]
    t1 = time.monotonic()
    p = subprocess.run([viewdex, "merge", *parts, "-o", out])
    if p.returncode != 0:
        print(f"ray_build: viewdex merge failed (exit {p.returncode}); the partitions are kept in {work}", file=sys.stderr)
        return 1
    print(f"ray_build: merged {n} partition(s) into {out} in {fmt_s(time.monotonic() - t1)}", flush=True)
    p = subprocess.run([viewdex, "verify", out])
    if p.returncode != 0:
        print(f"ray_build: viewdex verify {out} failed (exit {p.returncode})", file=sys.stderr)
        return 1
    if a.clean:
        shutil.rmtree(work)
    print(f"ray_build: done in {fmt_s(time.monotonic() - t_start)}: {out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
