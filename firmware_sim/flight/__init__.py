"""The flight software: what decides a command, apart from the world it flies in.

- :mod:`.stepping`: measurements in, a command out, the multi-rate loops scheduled inside
  (and the target timing model of a solve);
- :mod:`.stack`: the cascaded MPC flight stack (:class:`~.stack.FlightStack`), composed of
  :mod:`.governor` (the reference governor), :class:`mpcgen.flight_design.Feedforward` (the
  input feed-forward),
  :mod:`.frames` (body/world rotations) and :mod:`.latency` (the learnt motion-capture latency);
- :mod:`.mixer`: the actuator chain (rotor thrusts, PWM with battery compensation);
- the baselines flown beside the MPC: :mod:`.piv` (and :mod:`.piv_ideal`, on an idealised
  plant), :mod:`.px4` (a PX4-style cascade) and :mod:`.se3` (geometric SE(3) tracking).

This Python stack is the reference implementation of the generated flight C
(``NAME_flight.c``, :mod:`mpcgen.codegen.flight`): both are flown by the SIL and compared
tick by tick (tests/test_flight_c.py).
"""
