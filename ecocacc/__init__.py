"""ecocacc: Eco-CACC simulation and backward quasistatic energy evaluation for electric cars."""

__version__ = "0.1.0"
