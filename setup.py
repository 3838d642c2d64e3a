from pathlib import Path

from setuptools import find_packages, setup

here = Path(__file__).parent
setup(
    name="meshlab_filters",
    version="0.1.0",
    description="Structure and motion from Time-Varying Meshes: skeleton-based segmentation, "
                "markerless tracking and part registration as custom pymeshlab filters",
    long_description=(here / "README.md").read_text(encoding="utf-8") if (here / "README.md").exists() else "",
    long_description_content_type="text/markdown",
    license="GPL-3.0-or-later",
    python_requires=">=3.11",
    # the presets live in the top-level mlx_presets/ folder and are installed
    # as the package ``meshlab_filters.presets`` (found with importlib.resources);
    # the MeshLab plugin's C++ sources (meshlab_plugin/) likewise as
    # ``meshlab_filters.meshlab_plugin_sources``, so that ``meshlab-filters
    # meshlab-plugin install`` works after ``pip install .``
    packages=find_packages(include=["meshlab_filters", "meshlab_filters.*"])
    + ["meshlab_filters.presets", "meshlab_filters.meshlab_plugin_sources"],
    package_dir={"meshlab_filters.presets": "mlx_presets", "meshlab_filters.meshlab_plugin_sources": "meshlab_plugin"},
    package_data={"meshlab_filters.presets": ["*.mlx"],
                  "meshlab_filters.meshlab_plugin_sources": ["CMakeLists.txt", "*.h", "*.cpp", "*.md", "*.sh"],
                  # short trimmed CMU motion-capture clips (origin and terms in data/README.md)
                  "meshlab_filters.synthetic": ["data/*.bvh", "data/README.md"]},
    install_requires=[
        "pymeshlab==2025.7.post1",
        "numpy>=1.24",
        "scipy>=1.10",
        "networkx>=3.0",
        "fast-simplification>=0.1.7",
        "defusedxml>=0.7",
        "tqdm>=4.60",
        "scikit-image>=0.21",
        "matplotlib>=3.7",
        "pillow>=9",            # the transfer's animation (GIF); matplotlib needs it anyway
    ],
    extras_require={
        "test": ["pytest>=7", "hypothesis>=6", "bvh>=0.3", "playwright>=1.40", "dask[distributed]>=2024.1"],
        "makehuman": ["anny"],
        "dask": ["dask[distributed]>=2024.1"],
        # MP4 animations of 'transfer' (imageio-ffmpeg brings its own ffmpeg, about 165 MB installed)
        "video": ["imageio>=2.9", "imageio-ffmpeg>=0.4"],
    },
    entry_points={"console_scripts": ["meshlab-filters=meshlab_filters.cli:main"]},
)
