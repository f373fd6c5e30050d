"""Model files (MJCF) shipped with npcskills; installed as ``npcskills.assets``."""
