"""What the dashboard draws: the 3D scene, its geometry, the plots."""
