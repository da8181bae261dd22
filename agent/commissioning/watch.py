"""stub"""
class GeometryWatch: pass
class WatchState: pass
def check_geometry(cfg, frames): return None
