"""``npcskills sweep``: a grid of ordinary training runs on Ray Tune, and what they say together.

``plan`` turns ``--grid``/``--seeds`` into trials (every config checked before any work),
``trial`` is one trial (train, then eval) and knows nothing of Ray, ``tune`` runs the trials
on Ray Tune, ``results`` writes ``sweep.json`` and picks the recommended epsilon, ``page``
writes ``sweep.html``. Only ``tune`` imports Ray (the optional ``[sweep]`` extra).
"""
