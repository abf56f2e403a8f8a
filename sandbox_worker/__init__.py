"""The code that runs inside a sandboxed worker, and the wire format it shares with the grader.

Standard library only at import time; it holds no secrets, since the worker reads it.
"""
