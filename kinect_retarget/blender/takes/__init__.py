"""Takes after capture: bake a take onto the sidebar's rigs, and the headless ``bake`` command."""
