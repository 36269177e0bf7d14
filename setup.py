"""ament_python package gyro_sim; also installs with plain pip into a venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gyro_sim"

EXECUTABLES = {
    "gyro_sim": "gyro_sim.ros.sim_node:main",
    "gyro_monitor": "gyro_sim.app.monitor:main",
    "gyro_record": "gyro_sim.ros.record_node:main",
    "gyro_replay": "gyro_sim.ros.replay_node:main",
    "gyro_stack": "gyro_sim.app.stack:main",
    "gyro_predict": "gyro_sim.app.predict:main",
    "gyro_plot": "gyro_sim.app.plot:main",
    "gyro_sweep": "gyro_sim.app.sweep:main",
    "gyro_import": "gyro_sim.app.rig_import:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    package_data={PACKAGE: ["py.typed"], "gyro_monitor": ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    # The ROS 2 wheels (rclpy, message packages, an RMW) are deliberately not
    # listed: a machine with ROS from its distribution has them already.
    # requirements-ros.txt installs them from PyPI for a plain venv.
    install_requires=["setuptools", "numpy", "scipy", "PyYAML", "mcap>=1.1", "zstandard", "matplotlib",
                      "foxglove-sdk>=0.30",
                      # gyro_sweep: campaigns on Dask distributed, results as Parquet; pyarrow also reads
                      # a rig's CSV logs (gyro_sim.rigdata)
                      "dask[distributed]", "pyarrow",
                      # gyro_sim.rigdata: other drivers' rosbag2 bags, MCAP and sqlite3
                      "rosbags",
                      # gyro_monitor.residual_noise: Allan deviations with Greenhall's degrees of freedom
                      "allantools"],
    python_requires=">=3.10",
    zip_safe=True,
    maintainer="gyro_sim developers",
    maintainer_email="dev@gyro-sim.invalid",
    description="Gyroscopes on the rotating Earth: simulator, monitor and recorder for ROS 2 Jazzy",
    license="Apache-2.0",
    # what colcon test looks for (the ament_python convention; setuptools no longer knows tests_require)
    extras_require={"test": ["pytest"]},
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
