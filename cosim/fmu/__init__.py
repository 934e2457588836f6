"""What a built FMU says of itself (modelDescription.xml) and the per-user extraction cache."""
