"""Write the shipped icosphere meshes (levels 0-5) into capsule_fem/meshes/ (package data) with meshio."""
from capsule_fem.mesh.files import write_shipped_meshes

if __name__ == "__main__":
    for p in write_shipped_meshes():
        print(p)
