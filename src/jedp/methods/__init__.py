"""Learned methods: one :class:`Method` entry per method in one registry (``METHODS``).

A method is a name, how the training / evaluation env is wrapped, its SB3 algorithm, and its label and
colour in figures. Runner, evaluation, study, figures and CLI all read this registry. To add a method,
register a :class:`Method` here (or from your own code with :func:`register`).
"""

from jedp.methods.registry import METHODS, Method, get_method, method_names, register

__all__ = ["METHODS", "Method", "get_method", "method_names", "register"]
