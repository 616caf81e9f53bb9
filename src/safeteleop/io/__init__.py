"""Files a run leaves behind: MCAP logs (:mod:`.recording`) and videos (:mod:`.video`)."""
