"""Reference methods written against the public Method API only."""
