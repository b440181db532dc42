"""The paper's experiment (section VI) in simulation: trials, tables, plots."""
