"""The paper's experiments (Section VI), their results table and figures."""
