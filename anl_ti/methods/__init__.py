"""Localization methods by name: markov, aml, optimal, anl (the trained agent), and their registry."""
