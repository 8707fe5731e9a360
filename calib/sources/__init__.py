"""Robot logs, read into SI units (rad, m, s, N, N m) whatever their container."""
