"""Built-in Kalman alignment simulator: Monte Carlo validation of a schedule.

A simulated turntable test of the alignment (coarse alignment at position 1, then the
schedule with the fine-alignment Kalman filter), repeated over many seeded runs.

Modules
-------
truth
    Exact ideal IMU increments for the schedule's motion on the rotating Earth, and the
    IMU error model (per-run constants, white noise, Gauss-Markov bias, quantisation).
strapdown
    Quaternion attitude update with coning correction, velocity update with sculling
    and rotation compensation, vectorised over runs.
coarse
    Analytic coarse alignment from gravity and the Earth rate.
kalman
    The fine-alignment filter on the model of :mod:`schedopt.errormodel`.
montecarlo
    :func:`simulate`, :class:`SimulationResult` and the cost model :func:`estimate`.
_compiled
    The compiled (numba) kernel: IMU error model, compensation and mechanisation fused
    per run and sample; the same numbers as truth and strapdown to rounding.

Array layout
------------
Kernels that carry a run axis put it last and the component axis first: increments
``(3, K, R)``, quaternions ``(4, R)``, matrices ``(3, 3, R)``. The per-sample recursion
then works on contiguous rows of ``R`` values. Public results use the package's usual
layout, runs first (``errors`` is ``(runs, 3)``).
"""

from .montecarlo import SimulationResult, estimate, one_sigma, simulate

__all__ = ["simulate", "SimulationResult", "one_sigma", "estimate"]
