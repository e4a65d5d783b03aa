<!-- Scene for the 3-RPS manipulator, MASSLESS-LEG paper configuration: includes the mechanism
     rps3_massless.xml (generated) and adds floor, lights, cameras, a mocap "ghost" of the
     reference platform pose, and an offscreen buffer for 1920x1080 video frames. Written by hand.
     NEEDS rps3_mj.mjmodel.load(): MuJoCo softens the loop constraints by body_invweight0, which
     MJCF cannot set; with near-massless legs the loops are rubber when this file is loaded bare
     (legs 2 and 3 leave the platform as soon as the forces leave the home equilibrium). load()
     stiffens them and restores the full-precision geometry (models/README.md). For a scene that
     works bare in MuJoCo's viewer, open scene.xml (physical legs). -->
<mujoco model="rps3 scene">
  <include file="rps3_massless.xml"/>

  <statistic center="0 0 0.35" extent="1.0"/>

  <visual>
    <global offwidth="1920" offheight="1080" azimuth="135" elevation="-25"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0"
             width="512" height="3072"/>
    <texture name="groundplane" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
              reflectance="0.2"/>
    <material name="ghost_mat" rgba="0.2 0.9 0.3 0.35"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.5 -0.5 2.0" dir="-0.25 0.25 -1" directional="true"/>
    <light name="fill" pos="-1 1 1.5" dir="0.5 -0.5 -0.7" diffuse="0.3 0.3 0.3"
           castshadow="false"/>
    <!-- floor just below the 2 cm base plate (whose top face is Z = 0) -->
    <geom name="floor" pos="0 0 -0.025" size="0 0 0.05" type="plane" material="groundplane"
          contype="0" conaffinity="0"/>
    <camera name="iso" pos="1.3 -1.3 1.2" xyaxes="0.707 0.707 0 -0.4 0.4 0.825" fovy="45"/>
    <camera name="side" pos="0 -1.8 0.4" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <camera name="track" pos="1.0 -1.0 1.0" mode="targetbody" target="platform" fovy="40"/>
    <!-- reference pose for videos: set data.mocap_pos/mocap_quat; visual only -->
    <body name="ghost" mocap="true" pos="0 0 0.5">
      <geom name="ghost_plate" class="visual" mesh="platform_plate" material="ghost_mat"/>
      <site name="ghost_center" size="0.012" rgba="0.2 0.9 0.3 0.6" group="4"/>
    </body>
  </worldbody>
</mujoco>
