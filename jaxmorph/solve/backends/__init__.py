"""The host direct solvers, one module per family; each family registers only if its package
imports here (:mod:`jaxmorph.solve.pattern` holds the registry and the default choice).

=============  ==========================================  ===================================
name           package (pip)                                method
=============  ==========================================  ===================================
``pardiso``    ``pypardiso`` (pulls ``mkl``; x86-64 only)   MKL Pardiso on the upper triangle:
                                                            Cholesky (mtype 2), symmetric
                                                            indefinite LDLᵀ (mtype −2) when the
                                                            matrix is not positive definite;
                                                            METIS ordering once per pattern
                                                            (phase 11), numeric factorisation
                                                            per values (phase 22)
``mumps``      ``python-mumps`` (needs libmumps-seq-dev)    sequential MUMPS, symmetric LDLᵀ,
                                                            analysis once per pattern
``cholmod``    ``scikit-sparse`` (needs libsuitesparse-dev) CHOLMOD supernodal LLᵀ, symbolic
                                                            analysis once; LU fallback when
                                                            the matrix is not positive definite
``klu``        ``klujax``                                   KLU (SuiteSparse), symbolic
                                                            analysis once (slow on 3-D FE)
``superlu``    scipy                                        SuperLU, minimum-degree ordering on
                                                            Aᵀ + A, diagonal pivot threshold
                                                            0.01
``amg``        ``pyamg``                                    iterative: smoothed-aggregation
                                                            multigrid (rigid-body modes)
                                                            preconditioning CG, GMRES fallback;
                                                            the automatic choice above
                                                            :data:`~jaxmorph.solve.pattern.AMG_MIN_DOFS`
=============  ==========================================  ===================================

Every backend checks each solution (:class:`~jaxmorph.solve.backends.base.HostBackend`).
Errors are raised from ``_factorize`` / ``_solve``; :meth:`HostBackend.solve` turns them into an
all-NaN answer (its convention for Newton).

See ``benchmarks/bench_linear.py`` for the measurements behind
:func:`jaxmorph.solve.pattern.default_backend_name`.
"""

from jaxmorph.solve.backends import amg, cholmod, klu, mumps, pardiso, superlu
from jaxmorph.solve.backends.base import HostBackend, LinearSolverError, SingularMatrixError, variant

_FAMILIES = (pardiso, mumps, cholmod, klu, superlu, amg)

#: the backend classes installed here, by name (what :data:`jaxmorph.solve.pattern.BACKENDS` starts with)
INSTALLED: dict[str, type[HostBackend]] = {cls.name: cls for f in _FAMILIES for cls in f.BACKENDS}
#: variants that lost the benchmark, not registered: ``bench_linear.py --extra`` runs them
EXTRA_BACKENDS: dict[str, type[HostBackend]] = {cls.name: cls for f in _FAMILIES for cls in f.EXTRAS}

__all__ = ["EXTRA_BACKENDS", "INSTALLED", "HostBackend", "LinearSolverError", "SingularMatrixError",
           "variant"]
