"""Errors raised for bad user input: one clear line, never a JAX traceback."""


class BayesfootError(ValueError):
    """Bad input to bayesfoot; the message names what is wrong and where."""
