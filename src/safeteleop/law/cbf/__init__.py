"""The CBF side of the law: barriers, the CBF filter and the reference force (paper §III-A, B).

:mod:`.barriers` (``h``, ``∇h``, ``∇²h`` of each shape), :mod:`.filter` (the
second-order exponential CBF-QP and its solution ``u_cbf``) and :mod:`.reference_force`
(``F_ref = u_cbf − u_ref``).
"""
