"""The filter engine: the error-state EKF (its states, dynamics kernels, closed-loop run, noise
model and feed-back), pseudo-measurements as small measurement objects, the road vehicle's
motion constraints and the zero-velocity update, and the coasting of an outage. No method
lives here: insbench's baselines and learned rows are methods over it."""
