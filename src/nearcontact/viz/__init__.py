"""nearcontact.viz."""
