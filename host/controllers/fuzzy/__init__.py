"""The interval type-2 fuzzy system of the AT2FSMC: sets, type reducers, the rule base."""
