"""Export backends (installed as ``npcskills.exporters``); the ONNX backend comes later."""
