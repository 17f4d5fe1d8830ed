"""Risk: OBB collision tests, TTC / DRAC, warnings (LCEW, TTC, none) and the online Warner."""
