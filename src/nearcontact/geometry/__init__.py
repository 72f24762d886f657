"""nearcontact.geometry."""
