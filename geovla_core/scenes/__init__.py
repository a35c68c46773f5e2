"""Planning scenes on real maps: logged and generated traffic, expert trajectories, a front camera,
and the dataset on disk."""
