"""Zenoh mesh: session set-up, key space, message schema and validation, neighbour table, operator config."""
