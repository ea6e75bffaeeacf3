"""Launch files, stand configurations, operator tools and the stand runner."""
