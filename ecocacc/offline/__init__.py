"""Offline optimisation (thesis chapter 5).

- :mod:`.problem`: the benchmark problem and its strict YAML schema
  (``configs/offline_200m_24s.yaml``, ``configs/offline_tight.yaml``);
- :mod:`.pmp`: Pontryagin's analytical law (derivation in its docstring),
  closed-form phase propagation, shooting on the two constant costates;
- :mod:`.dp`: dynamic programming on a (speed, position) grid, vectorised;
- :mod:`.nlp`: direct transcription with CasADi + IPOPT (also with air drag);
- :mod:`.run`, :mod:`.plots`: ``ecocacc offline`` (table/JSON, Parquet, figures);

The full-information optimum (controller type ``offline-optimal``) is in
:mod:`ecocacc.optimum`. CasADi is imported only inside :mod:`.nlp` functions.
"""
