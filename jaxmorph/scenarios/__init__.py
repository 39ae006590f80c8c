"""The thesis's experiments as plain functions returning problems and records."""
