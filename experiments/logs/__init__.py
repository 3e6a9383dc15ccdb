"""Robot logs: a run exported as a ROS 2 bag (or CSV/Parquet), and estimators evaluated on recorded logs."""
