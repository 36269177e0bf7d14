"""The ROS workflow: colcon builds the ament_python package; the installed executables start."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from support import REPO


def _tracked_files():
    out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    return [p for p in out.decode().split("\0") if p]


def test_colcon_build_installs_executables_and_the_ament_index_entry(tmp_path, ros_env):
    src = tmp_path / "ws" / "src" / "gyro_sim"
    for rel in _tracked_files():
        if not (REPO / rel).is_file():
            continue  # deleted in the work tree but not yet committed
        dest = src / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, dest)
    colcon = Path(sys.executable).parent / "colcon"
    build = subprocess.run([str(colcon), "build", "--event-handlers", "console_direct-"], cwd=tmp_path / "ws",
                           env=ros_env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    install = tmp_path / "ws" / "install"
    lib = install / "gyro_sim" / "lib" / "gyro_sim"
    for exe in ("gyro_sim", "gyro_monitor", "gyro_record", "gyro_replay", "gyro_stack", "gyro_predict", "gyro_plot"):
        assert (lib / exe).is_file() and os.access(lib / exe, os.X_OK), exe
    assert (install / "gyro_sim" / "share" / "ament_index" / "resource_index" / "packages" / "gyro_sim").is_file()
    assert (install / "gyro_sim" / "share" / "gyro_sim" / "package.xml").is_file()
    assert (install / "gyro_sim" / "share" / "gyro_sim" / "config" / "moscow_stable.yaml").is_file()

    # Started from the install, as `ros2 run gyro_sim <exe>` would (cwd outside the source tree)
    script = (f". {install}/setup.sh && {lib}/gyro_predict --scenario equatorial_fig2_4 --json > predict.json && "
              f"{lib}/gyro_sim --ros-args -p revolutions:=1")
    run = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=ros_env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "done: 360 samples (1 revolutions)" in run.stderr
    import json

    predicted = json.loads((tmp_path / "predict.json").read_text())
    assert [round(c["mu"], 3) for c in predicted["first_order"]["cycles"]] == [0.18, 0.801]
    # the installed copy was used, not the source tree
    where = subprocess.run(["bash", "-c",
                            f". {install}/setup.sh && python3 -c 'import gyro_sim; print(gyro_sim.__file__)'"],
                           cwd=tmp_path, env=dict(ros_env, PATH=f"{Path(sys.executable).parent}:{ros_env['PATH']}"),
                           capture_output=True, text=True, timeout=60)
    assert where.stdout.strip().startswith(str(install)), where.stdout + where.stderr
