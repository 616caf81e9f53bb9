"""Studies: the paper's reproduction, its checks, sweeps over operators, reports, figures."""
