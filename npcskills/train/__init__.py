"""The trainer (imports torch): SMODICE expert ratios and DOI diverse skills.

See ``docs/method.md``. Nothing here is imported by ``import npcskills``.
"""
