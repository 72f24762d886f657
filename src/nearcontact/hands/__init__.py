"""nearcontact.hands."""
