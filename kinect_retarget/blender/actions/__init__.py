"""Action-driven rigs: the recognizer model, the live NLA player, baking recognised stretches, teaching labels."""
