"""The paper's experiments as data, their runner, findings, report and figures."""
