"""The ROS workflow: colcon builds the ament_python package; the installed executables start."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def test_colcon_build_installs_executables_and_the_ament_index_entry(tmp_path, ros_env, colcon_install):
    install, build = colcon_install
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    lib = install / "gyro_sim" / "lib" / "gyro_sim"
    for exe in ("gyro_sim", "gyro_monitor", "gyro_record", "gyro_replay", "gyro_stack", "gyro_predict", "gyro_plot"):
        assert (lib / exe).is_file() and os.access(lib / exe, os.X_OK), exe
    assert (install / "gyro_sim" / "share" / "ament_index" / "resource_index" / "packages" / "gyro_sim").is_file()
    assert (install / "gyro_sim" / "share" / "gyro_sim" / "package.xml").is_file()
    assert (install / "gyro_sim" / "share" / "gyro_sim" / "config" / "moscow_stable.yaml").is_file()
    assert (install / "gyro_sim" / "share" / "gyro_sim" / "launch" / "gyro_stack.launch.py").is_file()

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
