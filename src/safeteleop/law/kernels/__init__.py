"""The law compiled: the fused haptic step of every generator, and the one-sample fast path.

:mod:`.compiled` holds the Numba kernels (CBF rows, filter, projection, tank in one loop
over samples), :mod:`.qp` their exact solver of the multi-row CBF-QP; :mod:`.one_sample`
recognises the common one-sample case of the public kernels and runs it there. They
compute what the NumPy modules of :mod:`..cbf` and :mod:`..projection` do (tested).
"""
