"""Batched environments: B environments in one object, stepped by one kernel launch."""
