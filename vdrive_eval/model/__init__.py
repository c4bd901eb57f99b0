"""The VDRive model (torch); imported only by the model commands."""
