"""Per-participant fit of K and the CCL threshold by simulation (docs/design.md §7).

The full model (CCL + SCL) with fixed K ∈ [0, 1] and CCL threshold T ∈ [0, 1] is
fitted to a participant's per-level statistics; the competitor is the baseline (SCL
only, dynamic K, no CCL), which has no free parameter. The fit is in parts, each its
own module; callers import the module that holds a name:

* :mod:`analysis.fit.bank`: the simulation bank (common random numbers, the lattice,
  synthetic participants for recovery);
* :mod:`analysis.fit.likelihood`: the synthetic likelihood from simulated moments;
* :mod:`analysis.fit.optimise`: the grid, differential evolution, the posterior, AIC/BIC;
* :mod:`analysis.fit.ratings`: the probe ratings beside the counts;
* :mod:`analysis.fit.io`: a participant's data from the database, results to ``fit``;
* :mod:`analysis.fit.bench`: the fit's entries of ``soclab bench``.

What the statistics measure about K and how well the fit recovers known parameters
(the measured numbers): docs/recovery/.
"""
