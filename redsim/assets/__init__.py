"""Robot and object assets: the object catalog, mesh construction and the asset build."""
