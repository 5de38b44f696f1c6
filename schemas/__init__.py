"""Versioned JSON schemas shipped with sgmorph (table schemas, morphology spec, import mapping)."""
