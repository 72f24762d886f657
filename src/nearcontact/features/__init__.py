"""nearcontact.features."""
