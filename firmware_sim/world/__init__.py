"""The simulated world the flight software flies in, apart from the software itself.

- :mod:`.plant`: the nonlinear quadrotor (CasADi), its rotors, drag and battery, and
  :mod:`.plant_c`: its RK4 step compiled (CasADi's generated C through cffi);
- :mod:`.sensors`: motion capture, IMU, battery voltage and the velocity estimate;
- :mod:`.disturbances`: the external forces (the gust of scenario 3).
"""
