"""The scenario for other tools: the SSP archive with its OSP scenario file, the arms as URDF."""
