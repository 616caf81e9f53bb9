"""Human-subject studies: a Williams-ordered schedule, trials, NASA-TLX and statistics.

``safeteleop study init|run|analyze|power`` (:mod:`safeteleop.apps.cli.study`) runs
them: :mod:`.design` orders the conditions, :mod:`.protocol` writes and reads the
study's files, :mod:`.runner` flies a participant's remaining trials, resumably, with
:mod:`.trial`'s metrics and simulated participants, :mod:`.tables` appends the rows,
:mod:`.tlx` scores the questionnaire, :mod:`.analysis` and :mod:`.report` give the
statistics and ``report.html``, and :mod:`.power` sizes a study.
"""
