"""Scenarios, runners, reports and the command line. Imports everything; nothing imports it."""
