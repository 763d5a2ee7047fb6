"""Rigs: Blender 4.5/5.0 action API, rest data, bulk pose writing and the one keyer, IK constraints, Rigify, the driver."""
