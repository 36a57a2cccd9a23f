"""The paper's experiments as functions: the timing sweep (Fig. 3), Table III, the obstacle runs."""
