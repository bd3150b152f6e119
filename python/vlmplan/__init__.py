"""vlmplan: robot motion planning with language preferences."""
