"""Retrieval at scale: compact reference fits, their descriptors, a vector index and the
NMD re-rank of the few hundred candidates the index returns (above engine.matching)."""
