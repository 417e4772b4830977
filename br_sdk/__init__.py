"""br_sdk."""
