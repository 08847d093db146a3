"""``njit`` from numba where installed, else a stand-in that runs the function as Python.

numba turns the two per-sample loops (the simulator's RK4, the steady-state filter) from
seconds into milliseconds; the maths is the same without it.
"""
try:
    from numba import njit
except ImportError:  # pragma: no cover - exercised only where numba is absent
    def njit(*args, **kwargs):
        """Stand-in for numba.njit: run the function as plain Python."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

__all__ = ['njit']
