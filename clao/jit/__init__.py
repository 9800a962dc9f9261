"""Compiled (numba) passes of the host stages, one module per stage.

Importing numba takes about a quarter of a second, which every command that lists or
validates stages would pay if the stage modules imported it. So a stage module keeps its
Python and numpy parts and imports its passes from here inside the functions that run.
"""
