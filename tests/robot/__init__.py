"""Tests of the package of the same name, one module of tests per module of code."""
