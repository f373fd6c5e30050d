"""npcskills: learn several distinct NPC skills offline from recorded expert play.

Importing this package defines things and does nothing else: no environment is
registered, no logging is configured and torch is not imported. Characters are
registered with Gymnasium when :mod:`npcskills.envs` is imported.
"""

__version__ = "0.1.0"
