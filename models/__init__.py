"""Robot and organ models, generated tissue meshes and named scenarios."""
