"""kilotwin.analysis"""
