"""nearcontact.data."""
