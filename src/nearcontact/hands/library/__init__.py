"""nearcontact.hands.library."""
