#!/usr/bin/env python3
"""The launch file's bags, whole, time after time: ``ros2 launch`` under CPU hogs, counted in the bag.

    .venv/bin/python bench/bench_launch_bags.py [--runs 10] [--revolutions 20] [--hogs 1]

Each run is ``ros2 launch gyro_sim gyro_stack.launch.py scenario:=moscow_stable
revolutions:=N bag:=DIR`` (a colcon build of the tracked files, as the tests use,
and the ros2 tools of this venv), while ``--hogs`` busy loops compete for the
cores.  Every bag is read by an independent reader (rosbags) and must hold every
message of the monitor's outputs: one ``gyro/cone_angle`` per ``gyro/gimbal``
sample, and one ``gyro/cone_angle_mean`` per revolution the monitor counted (its
last ``/diagnostics`` status in the bag, ``revolutions``); ``whole`` is 1 when
both hold and the launch exited 0.  A benchmark that prints
a table, not a test: the tests (test_ros2_tools, test_two_instruments) check the
same on shorter runs.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

import support  # noqa: E402  (test/support.py: the suite's colcon build and claimed ROS domains)
from hogs import cpu_hogs  # noqa: E402

#: the hogs end by themselves after this long, whatever happens to this script, s
HOG_LIMIT_S = 3600
#: one launch may take this long before it counts as hung, s
RUN_TIMEOUT_S = 600


def _environment(install: Path, domain: int) -> Dict[str, str]:
    base = dict(os.environ, **support.ros_env(domain))
    base["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{base.get('PATH', '')}"
    dump = subprocess.run(["bash", "-c", f". {install}/setup.sh && env -0"], env=base, capture_output=True,
                          check=True).stdout
    return dict(item.split("=", 1) for item in dump.decode().split("\0") if "=" in item)


def count(bag: Path) -> Dict[str, object]:
    """Messages per topic, and the monitor's last revolution count, read with rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    counts: Dict[str, int] = {}
    revolutions = None
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/diagnostics":
                for status in reader.deserialize(raw, conn.msgtype).status:
                    if status.name.endswith("gyro_monitor"):
                        values = {kv.key: kv.value for kv in status.values}
                        if "revolutions" in values:
                            revolutions = int(values["revolutions"])
    return {"counts": counts, "revolutions": revolutions}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--revolutions", type=int, default=20)
    ap.add_argument("--hogs", type=int, default=1)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_launch_") as tmp:
        root = Path(tmp)
        install, build = support.colcon_build(root)
        if build.returncode != 0:
            print(build.stdout[-2000:] + build.stderr[-2000:], file=sys.stderr)
            return 1
        domain = support.claim_domain()
        env = _environment(install, domain)
        print(f"# {args.runs} launches of moscow_stable, {args.revolutions} revolutions, {args.hogs} CPU hog(s), "
              f"{os.cpu_count()} cores, ROS_DOMAIN_ID {domain}")
        print(f"{'run':>3} {'wall_s':>6} {'gimbal':>6} {'cone_angle':>10} {'means':>5} {'revs':>4} {'whole':>5}")
        whole = 0
        rows: List[str] = []
        with cpu_hogs(args.hogs, HOG_LIMIT_S):
            for run in range(1, args.runs + 1):
                bag = root / f"bag{run}"
                t0 = time.monotonic()
                cmd = ["ros2", "launch", "gyro_sim", "gyro_stack.launch.py", "scenario:=moscow_stable",
                       f"revolutions:={args.revolutions}", f"bag:={bag}"]
                proc = subprocess.Popen(cmd, env=env, cwd=root,
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                        start_new_session=True)
                try:
                    log, _ = proc.communicate(timeout=RUN_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGINT)  # Jazzy's launch stops its children on SIGINT only
                    log, _ = proc.communicate(timeout=60)
                wall = time.monotonic() - t0
                got = count(bag)
                c = got["counts"]
                gimbal, cone, means = (c.get(t, 0) for t in ("/gyro/gimbal", "/gyro/cone_angle",
                                                              "/gyro/cone_angle_mean"))
                ok = proc.returncode == 0 and gimbal > 0 and cone == gimbal and means == got["revolutions"]
                whole += ok
                rows.append(f"{run:3d} {wall:6.1f} {gimbal:6d} {cone:10d} {means:5d} {got['revolutions']!s:>4} "
                            f"{int(ok):5d}")
                print(rows[-1], flush=True)
                if not ok:
                    print(log[-3000:], file=sys.stderr)
        print(f"# whole: {whole} of {args.runs}")
        return 0 if whole == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
