"""Test helpers that run in processes of their own (robot servers independent of gspnr's)."""
