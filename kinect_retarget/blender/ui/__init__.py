"""The sidebar: property declarations, preferences, the one reader of ``scene.kinect``, operators, panels, overlay."""
