"""Unit tests of ``engine.simulate``'s Python parts (checks, chunks, dispatch): issue 15."""
