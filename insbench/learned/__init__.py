"""Learned methods: window features and their normaliser, the ridge control and the seed
paper's three ConvNet depths with their trainer, and the outage protocol's learned rows, each
a regressor composed with the filter engine (insbench.filters) and its measurements, made per
regressor and family from the registry's table (insbench.learned.rows)."""
