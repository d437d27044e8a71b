"""Planners behind one protocol: offline (default), Anthropic Claude, OpenAI-compatible local models."""
