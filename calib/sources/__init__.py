"""Robot logs, read into one :class:`calib.sources.log.RobotLog` whatever their container,
in SI units inside (s, rad, m, N, N m); degrees only where users write them (a table's
q_<joint> columns, a yarpdatadumper's positions).

- :mod:`.table` (CSV/Parquet logs), :mod:`.sweeps` (joint sweeps files), :mod:`.dumper`
  (yarpdatadumper folders), :mod:`.bag` (ROS 2 bags; the CDR fast path in :mod:`.cdr`):
  one reader per container;
- :mod:`.align`: stamp alignment with the stale and gap masks;
- :mod:`.static`: the static-stretch detector;
- :mod:`.limits`: the joint-limit screen (the evidence; the policy is the caller's).
"""
