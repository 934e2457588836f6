"""The MCAP log: topics and their messages, the writer (in process or a writer process), Foxglove's scene."""
