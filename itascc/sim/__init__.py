"""The MuJoCo plant of the paper's experiment: a cell built from the task's own robot files."""
