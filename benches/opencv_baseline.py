"""OpenCV's two-pass levelling pipeline on the benchmark frame of benches/warp.rs, for comparison.

Undistortion with cached CV_16SC2 maps + remap, then warpPerspective, bilinear, 2 threads: the way an
OpenCV user levels a distorted frame (two resamplings). Run: python3 benches/opencv_baseline.py
(needs opencv-python-headless and numpy).
"""
import cv2, numpy as np, time, sys
cv2.setNumThreads(2)
w,h=4090,3072
fx,fy,cx,cy=6428.2619,6425.1360,2061.0438,1546.1847
lam=-0.0994
img=(np.arange(w*h*3,dtype=np.uint32)*7%251).astype(np.uint8).reshape(h,w,3)
# undistortion maps for the division model: for each undistorted pixel, the distorted source
xs,ys=np.meshgrid(np.arange(w,dtype=np.float64),np.arange(h,dtype=np.float64))
nx=(xs-cx)/fx; ny=(ys-cy)/fy; r2=nx*nx+ny*ny
k=2/(1+np.sqrt(1-4*lam*r2))
mx=(nx*k*fx+cx).astype(np.float32); my=(ny*k*fy+cy).astype(np.float32)
m1,m2=cv2.convertMaps(mx,my,cv2.CV_16SC2)
H=np.array([[0.9837,0.0970,100.0557],[-0.1194,0.9824,521.4895],[0,0,1.0186]])
def run():
    t0=time.perf_counter(); u=cv2.remap(img,m1,m2,cv2.INTER_LINEAR); t1=time.perf_counter()
    o=cv2.warpPerspective(u,H,(w,h),flags=cv2.INTER_LINEAR); t2=time.perf_counter()
    return t1-t0,t2-t1
runs=[run() for i in range(30)]
tot=sorted(a+b for a,b in runs)
best=[min(r[0] for r in runs),min(r[1] for r in runs)]
print(f"opencv {cv2.__version__} threads {cv2.getNumThreads()}: remap {best[0]*1e3:.1f} ms, warpPerspective {best[1]*1e3:.1f} ms, "
      f"total best {sum(best)*1e3:.1f} ms, median {tot[len(tot)//2]*1e3:.1f} ms, mean {sum(tot)/len(tot)*1e3:.1f} ms (30 runs)")
