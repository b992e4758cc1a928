"""The full-information optimum (controller type ``offline-optimal``).

- :mod:`.nlp`: one NLP over a whole target trace with the controller model of
  :mod:`ecocacc.controller_model` (by default the evaluator-consistent one),
  the Eco-CACC's constraints and, by default, the baseline's end state;
- :mod:`.controller`: the optimum as a closed-loop controller, tracking its
  plan through the plant.

Chapter 5's offline benchmark (Pontryagin, DP, NLP) stays in :mod:`ecocacc.offline`.
CasADi is imported only inside :mod:`.nlp` functions.
"""
