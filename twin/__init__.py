"""kilotwin.twin"""
