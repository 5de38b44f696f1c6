"""Sample recordings and their mappings, shipped with sgmorph as package data: `sgmorph import
datasets/NAME` finds them from any directory (docs/importing.md, "Samples")."""
