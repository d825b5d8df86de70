"""Reports of runs: plots and report.md, the paper's Table 3, fault verdicts as text."""
