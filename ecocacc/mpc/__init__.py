"""Eco-CACC: the nonlinear MPC of thesis chapter 6.

- :mod:`.spec`: the scenario entry (``type: eco-cacc``), no CasADi;
- :mod:`.ocp`: the optimal control problem, built once with CasADi;
- :mod:`.controller`: the closed-loop controller with warm start and the
  failure policy.

CasADi is imported by :mod:`.ocp` and :mod:`.controller` only, so importing
this package (and the registry) does not load it.
"""
