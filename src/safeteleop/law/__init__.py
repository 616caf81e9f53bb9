"""The force law: barriers, the CBF filter, the reference force, storage, the projections.

The paper's §III, one module per piece: :mod:`.barriers`, :mod:`.cbf_filter`,
:mod:`.reference_force`, :mod:`.storage`, :mod:`.passivity`, :mod:`.l2_gain`, their
fused compiled kernel (:mod:`.compiled`), the stateful generators a loop calls
(:mod:`.generators`), the related-work baselines (:mod:`.baselines`) and the registry of
every law (:mod:`.registry`). Imports nothing of the package but :mod:`safeteleop.validation`.
"""
