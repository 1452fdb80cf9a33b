"""The closed loop: guidance, path tracking, the flight loop, its log and its metrics."""
