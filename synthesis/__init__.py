"""Design methods that turn a plant and weights into a controller."""
