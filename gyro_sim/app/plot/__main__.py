"""``python -m gyro_sim.app.plot``: the same as the ``gyro_plot`` console script."""

from gyro_sim.app.plot import main

if __name__ == "__main__":
    main()
