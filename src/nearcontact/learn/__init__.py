"""nearcontact.learn."""
