"""The discrete force controller, its Kalman velocity estimate, and its design from the bench."""
