"""Demo: bundled takes onto the bundled character, headless (``make demo``). Runs from a checkout only."""
