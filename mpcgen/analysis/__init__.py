"""What ``mpcgen check`` knows before any code is generated or flown.

- :mod:`.report`: each controller's report (sizes, conditioning, contradictory rows);
- :mod:`.cascade`: the linear multi-rate cascade lifted to its period, and
  :mod:`.observed_cascade`: the same with its observers in the loop (output feedback);
  :mod:`.cascade_check`: the stability, margins and time-scale separation reported from them;
- :mod:`.work_bound`: a worst-case bound on the work of ``NAME_qp`` beside each loop's budget,
  exact for the box QP over the region's partition (:mod:`mpcgen.partition`);
- :mod:`.costs`: the bytes of the generated data and the time budget of ``check --certify``.

It reads the config and the laws; the code generator does not import it.
"""
