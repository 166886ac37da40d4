"""NGSIM ingestion: loaders -> canonical SI tables -> fixed-length episodes -> cache."""
