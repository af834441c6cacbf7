"""Bayes filters behind the Filter interface: reset(env, likelihood) -> belief, step(belief, actions, likelihood, env) -> belief."""
