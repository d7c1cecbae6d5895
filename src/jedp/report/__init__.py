"""Reporting: figures, tables, the study report."""
