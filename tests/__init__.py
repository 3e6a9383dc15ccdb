"""visloss's tests, laid out as the packages they test (tests/robot, tests/estimators, tests/control, tests/experiments)."""
