"""Dataset and model card templates, rendered by the builders and training scripts on push."""
