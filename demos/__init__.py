"""The demo configs (`npcskills init` reads them) and the headless demo scripts beside them;
installed as ``npcskills.demos`` so that an installed package finds its demos."""
