"""The Create 2 hardware boundary: Open Interface bytes in, SI messages out."""
