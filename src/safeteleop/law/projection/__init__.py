"""The projections of the law: the storage function, passivity and the L2 gain (paper §III-C, D).

:mod:`.storage` (``V = (k_v/2)‖v‖²`` and its rates), :mod:`.passivity` (the baseline's
ball) and :mod:`.l2_gain` (the finite-L2-gain ball, corrected, and its energy tank).
"""
