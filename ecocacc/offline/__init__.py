"""Offline optimisation (thesis chapter 5) and the full-information optimum.

- :mod:`.problem`: the benchmark problem and its strict YAML schema
  (``configs/offline_200m_24s.yaml``, ``configs/offline_tight.yaml``);
- :mod:`.pmp`: Pontryagin's analytical law (derivation in its docstring),
  closed-form phase propagation, shooting on the two constant costates;
- :mod:`.dp`: dynamic programming on a (speed, position) grid, vectorised;
- :mod:`.nlp`: direct transcription with CasADi + IPOPT (also with air drag);
- :mod:`.run`, :mod:`.plots`: ``ecocacc offline`` (table/JSON, Parquet, figures);
- :mod:`.full_info`, :mod:`.optimal`: controller type ``offline-optimal``, one
  NLP over a whole target trace with the Eco-CACC's model, cost and
  constraints, tracked through the plant.

CasADi is imported only inside :mod:`.nlp` and :mod:`.full_info` functions.
"""
