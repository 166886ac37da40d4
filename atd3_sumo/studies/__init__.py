"""Studies: grids of SUMO runs with a question, paired comparisons and reports."""
