"""Pure-jnp geometry: quaternions, rotations, lines, cameras and the articulation transform."""
