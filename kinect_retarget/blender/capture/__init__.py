"""Live capture: the session (reader → slots → pipeline → pose bones), the reader client seam, extensions."""
