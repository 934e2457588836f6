"""Running a scenario: the master and its loop, the FMU instances, the output file, branching, the libcosim engine."""
