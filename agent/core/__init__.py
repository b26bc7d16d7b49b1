"""Pure pieces both an agent and the world need (no I/O, no world types): seeded random
streams and the radio's loss/partition model. world/ imports them from here."""
