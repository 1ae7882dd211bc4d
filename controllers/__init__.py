"""kilotwin.controllers"""
