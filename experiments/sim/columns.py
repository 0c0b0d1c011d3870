"""The columns of a run's 1 kHz time series (``timeseries.csv`` and ``SimResult.records``).

A module of its own, importing nothing, so that what only reads a time series (the figure
process, see :mod:`wmrlab.experiments.processes.figure`) does not load the compiled loop.
"""

#: Columns of ``timeseries.csv`` (SI units: m, rad, m/s, rad/s, N m, nu' units for d).
#: ``tau_r, tau_l`` are the motor torques applied (after the actuator limit); ``sat_r, sat_l``
#: are 1 where that wheel's torque was limited in the period, else 0; ``tau_f_r, tau_f_l`` the
#: friction torque on each wheel, N m (negative when it brakes forward rotation).
COLUMNS = (
    "t",
    "x",
    "y",
    "theta",
    "x_r",
    "y_r",
    "theta_r",
    "e1",
    "e2",
    "e3",
    "v",
    "omega",
    "v_c",
    "omega_c",
    "tau_r",
    "tau_l",
    "c1",
    "c2",
    "s1",
    "s2",
    "dv_c",
    "domega_c",
    "d_v",
    "d_omega",
    "m_true",
    "I_true",
    "sat_r",
    "sat_l",
    "tau_f_r",
    "tau_f_l",
)
