"""Crowds at scale: distinct faces planned once, made in shards on Dask, resumable."""
