"""Learned methods: window features and their normaliser, the ridge control and the seed
paper's three ConvNet depths with their trainer."""
