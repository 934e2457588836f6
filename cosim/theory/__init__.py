"""What the theory predicts for a scenario: Theorems 1 and 2, the compliant loop, the exact linearisation."""
