"""Write the shipped icosphere meshes (levels 0-5) into meshes/ with meshio."""
from capsule_fem.geometry import write_shipped_meshes

if __name__ == "__main__":
    for p in write_shipped_meshes():
        print(p)
