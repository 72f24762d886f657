"""nearcontact.grasp."""
