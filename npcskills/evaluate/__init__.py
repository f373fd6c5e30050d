"""Evaluation in the simulator, pictures and the HTML report (imports torch for the policies)."""
